"""Arm block (Fig. 2, 'robotic manipulator'): kinematics, mass properties and dynamics of a serial
chain (DH preset, DH TOML file or URDF)."""

from .model import Arm, combine_bodies, ed7220c, load_preset, preset_path
from .urdf_import import from_urdf

__all__ = ["Arm", "combine_bodies", "ed7220c", "from_urdf", "load_preset", "preset_path"]

"""The registry of NumPy reference twins: every registered block has one (tests/reference/).

A twin is the slow, obviously-correct NumPy version of a block's step, written from the
equations (stumpy's ``tests/naive.py``).  Each is marked where it is defined with
``@twin(kind, name)``; :func:`all_twins` imports every ``*_ref.py`` module beside this one, so a
new block's twin is one new file (``tests/reference/<name>_ref.py``) and nothing is edited here.
``tests/test_registry.py`` asserts that every registered block has a twin.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

import numpy as np

TWINS: dict = {}


def twin(kind: str, name: str):
    """Mark a function as the NumPy reference of block ``kind`` ``name``."""

    def deco(fn):
        TWINS[(kind, name)] = fn
        return fn

    return deco


def all_twins() -> dict:
    """``{(kind, name): function}`` of every twin in this folder."""
    for mod in pkgutil.iter_modules([str(Path(__file__).parent)]):
        if mod.name.endswith("_ref"):
            importlib.import_module(f"{__package__}.{mod.name}")
    return dict(TWINS)


# the blocks whose reference is one line: they pass a signal through or output zeros
@twin("reference", "step")
def step_ref(t, initial, final, t_step):
    """q_d = initial before t_step, final from t_step on; zero velocity and acceleration."""
    q = np.where(t >= t_step, final, initial).astype(float)
    return np.vstack([q, np.zeros_like(q), np.zeros_like(q)])


@twin("sensor", "ideal")
def ideal_sensor_ref(q):
    return np.array(q, dtype=float)


@twin("observer", "true_state")
def true_state_ref(q, qd):
    return np.vstack([q, qd]).astype(float)


@twin("estimator", "none")
def no_compensation_ref(n):
    return np.zeros(n)


@twin("estimator", "ideal")
def ideal_compensation_ref(tf_true):
    return np.array(tf_true, dtype=float)


@twin("actuator", "ideal")
def ideal_actuator_ref(tau_cmd):
    return np.array(tau_cmd, dtype=float)

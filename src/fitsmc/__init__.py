"""fitsmc: a fast, trustworthy lab for FIT-SMC control of n-DoF arms with LuGre friction."""

__version__ = "0.1.0"

from .arm import Arm, ed7220c

__all__ = ["Arm", "ed7220c", "__version__"]

# subpackages load on first use (PEP 562), so ``import fitsmc`` stays light and
# ``fitsmc.build.run_config(fitsmc.config.load_config(path))`` works after it
_SUBMODULES = frozenset({
    "arm", "blocks", "build", "checks", "cli", "compare", "config", "control", "controller", "deploy", "estimator",
    "friction", "io", "layout", "loop", "metrics", "montecarlo", "observer", "paper", "plant", "plots", "reference",
    "result", "sensors", "simulation",
})


def __getattr__(name):
    if name in _SUBMODULES:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'fitsmc' has no attribute {name!r}")

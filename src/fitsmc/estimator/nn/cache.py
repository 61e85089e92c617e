"""On-disk cache of the default-trained friction networks, keyed by a content hash.

Training the 3-10-1 net of a joint (:func:`~fitsmc.estimator.nn.train_default`) costs ~2-3 CPU
seconds; every process that builds an NN estimator (each Monte Carlo worker, ``fitsmc compare``,
a tuning trial) used to pay it again.  :func:`trained_net` looks the fit up in
``$FITSMC_CACHE_DIR/nn`` (default ``$XDG_CACHE_HOME/fitsmc/nn``, else ``~/.cache/fitsmc/nn``) under
the SHA-256 of everything the fit depends on: the LuGre parameters of the joint, the training
settings (hidden units, seed, duration, speed range), the versions of fitsmc, numpy and scipy, and
the source text of the training code.  A hit is the same network bit for bit (the ``.npz`` of
:mod:`.files` stores float64 arrays exactly), so results do not depend on whether the cache was
warm.  ``FITSMC_CACHE_DIR=off`` (or an empty value) disables it; an unreadable, corrupt or foreign
cache file is retrained and replaced; a cache folder that cannot be written is skipped silently
(the fit is still returned).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

#: environment variable naming the cache root ("off" or empty: no disk cache)
CACHE_ENV = "FITSMC_CACHE_DIR"
#: bumps when the key's contents change meaning
KEY_VERSION = 1


def cache_root() -> Path | None:
    """The cache's root folder, or None when disabled by :data:`CACHE_ENV`."""
    v = os.environ.get(CACHE_ENV)
    if v is not None:
        return None if v.strip().lower() in ("", "off", "0", "none") else Path(v)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "fitsmc"


def _code_digest() -> str:
    from . import estimator, packed, training, training_data
    from ... import friction

    h = hashlib.sha256()
    for mod in (estimator, packed, training, training_data, friction):
        try:
            h.update(Path(str(mod.__file__)).read_bytes())
        except (OSError, TypeError):            # frozen / zipped: the versions still key it
            h.update(mod.__name__.encode())
    return h.hexdigest()


def cache_key(friction_key: tuple, hidden_units: int, seed: int, duration: float, v_max: float) -> str:
    """SHA-256 (hex) of every ingredient of one default fit (see the module docstring)."""
    import numpy as np
    import scipy

    from ... import __version__

    ing = {"v": KEY_VERSION, "lugre": [float(x).hex() for x in friction_key], "hidden_units": int(hidden_units),
           "seed": int(seed), "duration": float(duration).hex(), "v_max": float(v_max).hex(),
           "versions": [__version__, np.__version__, scipy.__version__], "code": _code_digest()}
    return hashlib.sha256(json.dumps(ing, sort_keys=True).encode()).hexdigest()


def _train(friction_key, hidden_units, seed, duration, v_max):
    from ...friction import LuGre
    from .training_data import train_default

    f = LuGre(1, sigma0=friction_key[0], sigma1=friction_key[1], sigma2=friction_key[2],
              tau_coulomb=friction_key[3], tau_static=friction_key[4], omega_stribeck=friction_key[5],
              exponent=friction_key[6])
    return train_default(f, joint=0, seed=seed, duration=duration, v_max=v_max, hidden_units=hidden_units)


def trained_net(friction_key: tuple, hidden_units: int, seed: int, duration: float, v_max: float):
    """The default fit for one joint's LuGre parameters ``friction_key`` (sigma0, sigma1, sigma2,
    tau_coulomb, tau_static, omega_stribeck, exponent): from the disk cache, or trained and stored."""
    from .estimator import FrictionNN

    root = cache_root()
    if root is None:
        return _train(friction_key, hidden_units, seed, duration, v_max)
    path = root / "nn" / f"{cache_key(friction_key, hidden_units, seed, duration, v_max)}.npz"
    if path.is_file():
        try:
            return FrictionNN.load(path)
        except (ValueError, OSError, TypeError):
            pass                                    # corrupt or foreign: retrain and replace below
    net = _train(friction_key, hidden_units, seed, duration, v_max)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        net.save(path)                              # atomic (io.atomic_open): readers never see half a file
    except OSError:
        pass                                        # read-only or full disk: the fit is still good
    return net

"""Weights files of the friction network: a bounded, pickle-free ``.npz``.

:func:`save` writes an ``.npz`` of plain float arrays plus a 0-d unicode array ``meta`` holding
JSON (format name, version, hyper-parameters); :func:`load` reads it with ``allow_pickle=False``
and refuses anything else with a one-line ``ValueError``.  :class:`FrictionNN.save
<fitsmc.estimator.nn.FrictionNN>` and ``FrictionNN.load`` call these.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np

from ...io import atomic_open, load_npz_safe
from .packed import N_INPUTS

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "MAX_FILE_BYTES", "save", "load"]

FORMAT_NAME = "fitsmc.FrictionNN"
FORMAT_VERSION = 1
MAX_FILE_BYTES = 64 << 20    # uncompressed bytes of a weights file (a 3-H-1 net is a few kB)


def _short(v, n: int = 80) -> str:
    """``repr(v)`` cut to ``n`` characters (a hostile file must not be echoed whole)."""
    r = repr(v)
    return r if len(r) <= n else r[:n] + f"... ({len(r)} chars)"


ARRAYS = {  # key -> shape builder from H
    "coefs_hidden": lambda H: (H, N_INPUTS),
    "intercepts_hidden": lambda H: (H,),
    "coefs_out": lambda H: (H,),
    "intercept_out": lambda H: (),
    "x_min": lambda H: (N_INPUTS,),
    "x_max": lambda H: (N_INPUTS,),
    "y_min": lambda H: (),
    "y_max": lambda H: (),
    "loss": lambda H: (),
    "validation_loss": lambda H: (),
}


def save(est, path) -> Path:
    """Write an ``.npz`` (plain float arrays + JSON ``meta``); returns the path written.

    Like ``np.savez``, ``.npz`` is appended when ``path`` does not end with it.
    """
    est._check_fitted()
    params = est.get_params()
    rs = params["random_state"]
    if not (rs is None or (isinstance(rs, (int, np.integer)) and not isinstance(rs, bool))):
        params["random_state"] = None   # generators are not serialisable; only recorded as None
    elif rs is not None:
        params["random_state"] = int(rs)
    meta = {
        "format": FORMAT_NAME, "version": FORMAT_VERSION, "params": params,
        "n_iter": int(est.n_iter_), "stop_reason": str(est.stop_reason_),
    }
    path = Path(os.fspath(path))
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    arrays = {
        "coefs_hidden": est.coefs_hidden_, "intercepts_hidden": est.intercepts_hidden_,
        "coefs_out": est.coefs_out_, "intercept_out": est.intercept_out_,
        "x_min": est.x_min_, "x_max": est.x_max_, "y_min": est.y_min_, "y_max": est.y_max_,
        "loss": est.loss_, "validation_loss": est.validation_loss_,
    }
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
    with atomic_open(path, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    return path


def load(cls, path):
    """Read a file written by :meth:`save` (``allow_pickle=False``); ValueError otherwise."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"FrictionNN.load: path must be a str or os.PathLike, got {type(path).__name__}")
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(errno.ENOENT, "no such file", path)
    # bounded: sizes checked from the zip directory before inflating; a flipped byte, a bad CRC,
    # truncation or pickled content is a one-line ValueError
    try:
        arrays = load_npz_safe(path, max_bytes=MAX_FILE_BYTES, kind="FrictionNN .npz")
    except ValueError as exc:
        why = str(exc).removeprefix(f"{path}: ")
        raise ValueError(f"FrictionNN.load: {path!r} is not a FrictionNN .npz file ({why})") from None
    for key in ["meta", *ARRAYS]:
        if key not in arrays:
            raise ValueError(f"FrictionNN.load: {path!r} lacks key {key!r}")
    meta_arr = arrays.pop("meta")
    if meta_arr.shape != () or meta_arr.dtype.kind != "U":
        raise ValueError(f"FrictionNN.load: key 'meta' must be a 0-d unicode array, got dtype {meta_arr.dtype}, shape {meta_arr.shape}")
    try:
        meta = json.loads(str(meta_arr))
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"FrictionNN.load: key 'meta' is not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise ValueError(f"FrictionNN.load: key 'meta' does not describe a {FORMAT_NAME} file")
    if meta.get("version") != FORMAT_VERSION:
        raise ValueError(f"FrictionNN.load: unsupported format version {_short(meta.get('version'))} "
                         f"(this code reads {FORMAT_VERSION})")
    params = meta.get("params")
    if not isinstance(params, dict) or set(params) - set(cls._get_param_names()):
        raise ValueError(f"FrictionNN.load: key 'meta' has invalid params {_short(params)}")
    n_iter = meta.get("n_iter", 0)
    if isinstance(n_iter, bool) or not isinstance(n_iter, int) or not 0 <= n_iter < 2**31:
        raise ValueError(f"FrictionNN.load: meta.n_iter must be an integer in [0, 2^31), got {_short(n_iter)}")
    rs = params.get("random_state")
    if not (rs is None or (isinstance(rs, int) and not isinstance(rs, bool) and 0 <= rs < 2**32)):
        raise ValueError(f"FrictionNN.load: meta.params.random_state must be null or an integer in [0, 2^32), "
                         f"got {_short(rs)}")
    for key in ARRAYS:
        if arrays[key].dtype.kind not in "fiu":
            raise ValueError(f"FrictionNN.load: key {key!r} must be a float array, got dtype {arrays[key].dtype}")
    H = arrays["coefs_hidden"].shape[0] if arrays["coefs_hidden"].ndim == 2 else -1
    for key, shape in ARRAYS.items():
        want = shape(H)
        if H < 1 or arrays[key].shape != want:
            raise ValueError(f"FrictionNN.load: key {key!r} must have shape {shape('H')}, got {arrays[key].shape}")
        arrays[key] = arrays[key].astype(np.float64)
        if key not in ("loss", "validation_loss") and not np.all(np.isfinite(arrays[key])):
            raise ValueError(f"FrictionNN.load: key {key!r} must be finite")
    if np.any(arrays["x_max"] <= arrays["x_min"]) or not arrays["y_max"] > arrays["y_min"]:
        raise ValueError("FrictionNN.load: keys 'x_max'/'y_max' must exceed 'x_min'/'y_min'")
    est = cls(**params)
    try:
        if est._validate_hyper()[0] != H:
            raise ValueError(f"hidden_units = {_short(est.hidden_units)} but the weights have {H} hidden units")
    except (ValueError, TypeError, OverflowError) as exc:
        raise ValueError(f"FrictionNN.load: meta.params: {str(exc)[:200]}") from None
    est.coefs_hidden_ = arrays["coefs_hidden"]
    est.intercepts_hidden_ = arrays["intercepts_hidden"]
    est.coefs_out_ = arrays["coefs_out"]
    est.intercept_out_ = float(arrays["intercept_out"])
    est.x_min_, est.x_max_ = arrays["x_min"], arrays["x_max"]
    est.y_min_, est.y_max_ = float(arrays["y_min"]), float(arrays["y_max"])
    est.loss_ = float(arrays["loss"])
    est.validation_loss_ = float(arrays["validation_loss"])
    est.n_iter_ = n_iter
    est.stop_reason_ = str(meta.get("stop_reason", ""))[:200]
    est.n_features_in_ = N_INPUTS
    return est

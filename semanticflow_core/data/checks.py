"""Checks shared by the readers of scene, label and prediction files: a dataset read
from a file becomes an array of the wanted dtype and shape, or one InputError naming
the file, the frame and the key."""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from ..errors import InputError


def whole_numbers(where: str, key: str, raw: np.ndarray, dtype: Any) -> np.ndarray:
    """``raw`` as the integer ``dtype``: data of another type must hold whole numbers in
    the dtype's range, since a cast would turn NaN, 1e30 or 300 into an arbitrary id."""
    info = np.iinfo(dtype)
    v = raw.astype(np.float64)
    ok = np.isfinite(v) & (v == np.round(v)) & (v >= info.min) & (v <= info.max)
    if not ok.all():
        raise InputError(
            where, f"'{key}' must hold whole numbers in {info.min}..{info.max} "
            f"({int((~ok).sum())} values do not)",
        )  # fmt: skip
    return v.astype(dtype)


def as_dtype(where: str, key: str, value: Any, dtype: Any) -> np.ndarray:
    """A dataset (read here, so a corrupt one is this error too) or a value as ``dtype``
    (integer keys checked by :func:`whole_numbers`)."""
    try:
        if isinstance(value, h5py.Dataset):
            value = value[()]
        raw = np.asarray(value)
        whole = np.issubdtype(np.dtype(dtype), np.integer) and raw.dtype != dtype
        raw = raw.astype(np.float64 if whole else dtype)
    except (OSError, ValueError, TypeError, AttributeError) as e:
        raise InputError(where, f"cannot read '{key}' ({str(e).splitlines()[0]})") from None
    return whole_numbers(where, key, raw, dtype) if whole else raw


def per_point(where: str, key: str, value: Any, n: int, dtype: Any) -> np.ndarray:
    """A (n,) array of ``dtype``."""
    a = as_dtype(where, key, value, dtype)
    if a.ndim != 1:
        raise InputError(where, f"'{key}' must have shape (N,), got {a.shape}")
    if len(a) != n:
        raise InputError(where, f"'{key}' has {len(a)} rows but there are {n} points")
    return a


def matrix4(where: str, key: str, value: Any) -> np.ndarray:
    """A finite (4, 4) float64 matrix."""
    T = as_dtype(where, key, value, np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InputError(where, f"{key} must be a finite (4, 4) matrix")
    return T


def scalar(where: str, key: str, value: Any) -> float:
    """A float scalar (NaN allowed: "not measured")."""
    v = as_dtype(where, key, value, np.float64)
    if v.shape != ():
        raise InputError(where, f"'{key}' must be a number, got shape {v.shape}")
    return float(v)


def text(value: Any) -> str:
    """A string attribute or dataset, undecodable bytes replaced."""
    if isinstance(value, h5py.Dataset | np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, bytes | np.bytes_):
        return bytes(value).decode("utf-8", errors="replace")
    return str(value)

"""Argument checks shared by the geometry and reach cores; each failure names the argument.

One validator for arrays (:func:`as_float_array`) and the few scalar checks built on it.
Every message starts with the argument's name, then what was expected and what came.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from nerfreach.errors import NerfreachError


def as_float_array(
    value: Any,
    name: str,
    shape: tuple[int | None, ...] | None = None,
    *,
    ndim: int | None = None,
    copy: bool = False,
) -> np.ndarray:
    """``value`` as a finite float64 array, of ``shape`` (None entries: any size) or ``ndim``.

    Args:
        value: anything numpy turns into numbers.
        name: the argument's name, quoted first in every message.
        shape: the expected shape, ``None`` for a free axis; ``None`` for no shape check.
        ndim: the expected number of axes (when no ``shape`` is given).
        copy: return a fresh array even when ``value`` already is a float64 array.

    Raises:
        NerfreachError: naming ``name`` when the values are not numbers, the shape is wrong
            or a value is NaN or infinite.
    """
    try:
        array = np.array(value, dtype=np.float64) if copy else np.asarray(value, np.float64)
    except (TypeError, ValueError) as error:
        raise NerfreachError(
            f"{name}: expected an array of numbers, got {type(value).__name__} ({error})"
        ) from None
    if shape is not None:
        if array.ndim != len(shape) or any(
            s is not None and s != actual for s, actual in zip(shape, array.shape, strict=True)
        ):
            expected = "(" + ", ".join("k" if s is None else str(s) for s in shape)
            expected += ",)" if len(shape) == 1 else ")"
            raise NerfreachError(f"{name}: expected shape {expected}, got shape {array.shape}")
    elif ndim is not None and array.ndim != ndim:
        raise NerfreachError(f"{name}: expected a {ndim}-D array, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise NerfreachError(f"{name}: values must be finite (no NaN or inf)")
    return array


def as_finite_array(value: Any, name: str, ndim: int | None = None) -> np.ndarray:
    """A fresh finite float64 copy of ``value`` with ``ndim`` axes (see :func:`as_float_array`)."""
    return as_float_array(value, name, ndim=ndim, copy=True)


def as_directions(directions: Any, dim: int, name: str = "directions") -> tuple[np.ndarray, bool]:
    """Returns ``directions`` as a (k, dim) array and whether one (dim,) vector was given."""
    array = as_float_array(directions, name, copy=True)
    single = array.ndim == 1
    if single:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != dim:
        raise NerfreachError(
            f"{name}: expected shape ({dim},) or (k, {dim}), got {np.shape(directions)}"
        )
    if array.shape[0] == 0:
        raise NerfreachError(f"{name}: expected at least one direction")
    return array, single


def as_time(value: Any, name: str = "t") -> float:
    """Returns ``value`` as a finite float >= 0."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.ndarray)):
        raise NerfreachError(f"{name}: expected a number of seconds, got {type(value).__name__}")
    scalar = np.asarray(value)
    if scalar.ndim != 0:
        raise NerfreachError(f"{name}: expected a scalar time, got shape {scalar.shape}")
    time = float(value)
    if not np.isfinite(time) or time < 0.0:
        raise NerfreachError(f"{name}: expected a finite time >= 0 s, got {time}")
    return time


def as_count(value: Any, name: str, minimum: int = 1) -> int:
    """Returns ``value`` as an int >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral,)):
        raise NerfreachError(f"{name}: expected an integer, got {value!r}")
    if int(value) < minimum:
        raise NerfreachError(f"{name}: expected an integer >= {minimum}, got {value}")
    return int(value)

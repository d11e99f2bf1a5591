"""Argument checks shared by the reach modules; each failure names the argument."""

from __future__ import annotations

import numbers

import numpy as np

from nerfreach.errors import NerfreachError


def as_finite_array(value, name: str, ndim: int | None = None) -> np.ndarray:
    """Returns ``value`` as a float64 array, checking it is numeric, finite and of ``ndim``."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise NerfreachError(
            f"{name}: expected an array of numbers, got {type(value).__name__}"
        ) from error
    if ndim is not None and array.ndim != ndim:
        raise NerfreachError(f"{name}: expected a {ndim}-D array, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise NerfreachError(f"{name}: values must be finite (no NaN or inf)")
    return array


def as_directions(directions, dim: int, name: str = "directions") -> tuple[np.ndarray, bool]:
    """Returns ``directions`` as a (k, dim) array and whether one (dim,) vector was given."""
    array = as_finite_array(directions, name)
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


def as_time(value, name: str = "t") -> float:
    """Returns ``value`` as a finite float >= 0."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.ndarray)):
        raise NerfreachError(f"{name}: expected a number of seconds, got {type(value).__name__}")
    if np.ndim(value) != 0:
        raise NerfreachError(f"{name}: expected a scalar time, got shape {np.shape(value)}")
    time = float(value)
    if not np.isfinite(time) or time < 0.0:
        raise NerfreachError(f"{name}: expected a finite time >= 0 s, got {time}")
    return time


def as_count(value, name: str, minimum: int = 1) -> int:
    """Returns ``value`` as an int >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral,)):
        raise NerfreachError(f"{name}: expected an integer, got {value!r}")
    if int(value) < minimum:
        raise NerfreachError(f"{name}: expected an integer >= {minimum}, got {value}")
    return int(value)

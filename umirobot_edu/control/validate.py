"""Input checks shared by the control layer: vectors of numbers and unit quaternions.

Each check returns a float array and raises ``ValueError`` saying what was
wrong and what was expected.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["as_vector", "as_unit_quaternion"]


def as_vector(x, n: int, name: str, unit: str) -> np.ndarray:
    """``x`` as a finite float array of shape ``(n,)``.

    Parameters
    ----------
    x : array_like
        The values.
    n : int
        The expected length.
    name, unit : str
        How the error message calls ``x`` and its unit, e.g. ``"q"``, ``"radians"``.

    Returns
    -------
    numpy.ndarray
        ``x`` itself when it already is a finite float64 array of shape (n,), else a new array.

    Raises
    ------
    ValueError
        If ``x`` is not ``n`` finite numbers.

    Examples
    --------
    >>> as_vector([0.1, 0.2, 0.3], 3, "t_d", "metres")
    array([0.1, 0.2, 0.3])
    """
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be {n} numbers ({unit}), got {x!r}") from exc
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) ({unit}), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite ({unit}), got {arr.tolist()}")
    return arr


def as_unit_quaternion(h, name: str = "r_d") -> np.ndarray:
    """``h / ||h||`` for a finite, non-zero quaternion ``[w, x, y, z]``.

    Raises
    ------
    ValueError
        If ``h`` is not 4 finite numbers or its norm is below 1e-9.

    Examples
    --------
    >>> as_unit_quaternion([2.0, 0.0, 0.0, 0.0])
    array([1., 0., 0., 0.])
    """
    try:
        arr = np.asarray(h, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a unit quaternion [w, x, y, z], got {h!r}") from exc
    if arr.shape != (4,):
        raise ValueError(f"{name} must be a quaternion of shape (4,) as [w, x, y, z], got shape {arr.shape}")
    norm = math.sqrt(float(arr @ arr)) if np.isfinite(arr).all() else math.nan
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(
            f"{name} must be a finite, non-zero quaternion [w, x, y, z] (it is normalised), got {arr.tolist()}"
        )
    return arr / norm

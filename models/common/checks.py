"""Input checks shared by every public function that takes user data."""
from __future__ import annotations

import numpy as np

from .errors import CuebenchError


def as_float_array(x, name: str, ndim: int | tuple[int, ...] | None = None,
                   shape: tuple | None = None, min_rows: int | None = None) -> np.ndarray:
    """Return ``x`` as a finite float64 array or raise :class:`CuebenchError`.

    Parameters
    ----------
    x : array-like
    name : str
        What the array is, for the error message.
    ndim : int or tuple of int, optional
        Allowed numbers of dimensions.
    shape : tuple, optional
        Required shape; ``None`` entries are free axes, e.g. ``(None, 3)``.
    min_rows : int, optional
        Fewest entries along the first axis.

    Returns
    -------
    arr : ndarray
        float64, finite.

    Raises
    ------
    CuebenchError
        Complex or non-numeric values, wrong dimensions or shape, NaN or inf, too few rows.
    """
    if np.iscomplexobj(x):   # a float cast would drop the imaginary part with only a warning
        raise CuebenchError(f"{name}: complex values, expected real numbers")
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CuebenchError(f"{name}: not numeric ({exc})") from None
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else ndim
        if arr.ndim not in allowed:
            raise CuebenchError(f"{name}: expected {' or '.join(map(str, allowed))}-D array, got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
            raise CuebenchError(f"{name}: expected shape {want}, got {arr.shape}")
    if arr.size and not np.all(np.isfinite(arr)):
        bad = "NaN" if np.isnan(arr).any() else "inf"
        raise CuebenchError(f"{name}: contains {bad} values")
    if min_rows is not None and (arr.ndim == 0 or arr.shape[0] < min_rows):
        n = 0 if arr.ndim == 0 else arr.shape[0]
        raise CuebenchError(f"{name}: too few points ({n}, need at least {min_rows})")
    return arr


def check_probability(x, name: str) -> np.ndarray:
    """Check that every value is finite and in [0, 1].

    Parameters
    ----------
    x : array-like
    name : str

    Returns
    -------
    arr : ndarray
    """
    arr = as_float_array(x, name)
    if arr.size and (arr.min() < 0.0 or arr.max() > 1.0):
        raise CuebenchError(f"{name}: values must lie in [0, 1] (got {arr.min():.3g}..{arr.max():.3g})")
    return arr


def check_spd(cov, name: str) -> np.ndarray:
    """Check symmetric positive definite matrices.

    Parameters
    ----------
    cov : array-like of shape (..., D, D)
    name : str

    Returns
    -------
    cov : ndarray of shape (..., D, D)

    Raises
    ------
    CuebenchError
        Not square, not symmetric, or not positive definite.
    """
    cov = as_float_array(cov, name)
    if cov.ndim < 2 or cov.shape[-1] != cov.shape[-2]:
        raise CuebenchError(f"{name}: expected square matrices (..., D, D), got {cov.shape}")
    if not np.allclose(cov, np.swapaxes(cov, -1, -2), rtol=1e-8, atol=1e-12):
        raise CuebenchError(f"{name}: covariance matrices must be symmetric")
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise CuebenchError(f"{name}: covariance matrices must be positive definite") from None
    return cov

"""Where the two Bayesian stacks this project runs on differ, one function each.

Python 3.11 installs PyMC 5 with ArviZ 0.x; Python 3.12 and later install PyMC 6 with ArviZ 1
(pyproject.toml). ArviZ 1 replaced ``arviz.InferenceData`` by :class:`xarray.DataTree` (PyMC 6's
``pm.sample`` and nutpie return one), moved the statistics into arviz-stats with renamed arguments
(``hdi_prob`` became ``prob``, ``default_dims`` became ``sample_dims``), and keeps the array
functions in ``arviz_stats.base.array_stats``, where ``psislw`` takes the log-likelihood (the
negative log weights) instead of the log weights; ``az.from_dict`` takes one
mapping of groups instead of one keyword per group. The rest of the code calls these functions and
never asks which stack it is on.

nutpie 0.16.11 (on 3.12+; 3.11 stops at 0.16.8) added a required field, ``shared_var_keys``, to the
model object built by hand around the compiled log densities (:func:`nutpie_compiled_model`).
It renamed the low-rank mass matrix option (:func:`nutpie_mass_matrix`). PyTensor 3 (under PyMC 6)
compiles with its Numba linker by default, PyTensor 2 with C ops (:func:`pytensor_links_c`).

Two differences need no function here, because one call works on both stacks: ``pm.sample`` is
always given ``nuts_sampler`` (PyMC 6 picks nutpie by itself when it is installed, PyMC 5 its own
NUTS), and posterior predictive draws are taken from the posterior as a Dataset.
"""
from __future__ import annotations

from importlib.metadata import version

import numpy as np
import xarray as xr

#: True on ArviZ 1 (DataTree results), False on ArviZ 0.x (InferenceData results).
ARVIZ_1 = int(version("arviz").split(".")[0]) >= 1


def groups(idata) -> list[str]:
    """Names of the groups of a sampling result (``"posterior"``, ``"sample_stats"``, ...).

    Parameters
    ----------
    idata : arviz.InferenceData or xarray.DataTree

    Returns
    -------
    names : list of str
    """
    if isinstance(idata, xr.DataTree):
        return list(idata.children)
    return list(idata.groups())


def group(idata, name: str) -> xr.Dataset:
    """One group of a sampling result as an :class:`xarray.Dataset` (shares its data).

    Parameters
    ----------
    idata : arviz.InferenceData or xarray.DataTree
    name : str
        The group, e.g. ``"posterior"``.

    Returns
    -------
    ds : xarray.Dataset
    """
    if name not in groups(idata):
        raise KeyError(f"the sampling result has no {name!r} group (it has {groups(idata)})")
    node = idata[name]
    return node.to_dataset() if isinstance(node, xr.DataTree) else node


def add_group(idata, name: str, ds: xr.Dataset) -> None:
    """Add (or replace) the group ``name`` holding ``ds``, in place.

    Parameters
    ----------
    idata : arviz.InferenceData or xarray.DataTree
    name : str
    ds : xarray.Dataset
    """
    if not isinstance(ds, xr.Dataset):
        raise TypeError(f"group {name!r}: expected an xarray Dataset, got {type(ds).__name__}")
    if isinstance(idata, xr.DataTree):
        idata[name] = xr.DataTree(ds)
    else:
        if name in idata.groups():
            del idata[name]
        idata.add_groups({name: ds})


def extend(idata, other) -> None:
    """Add to ``idata``, in place, the groups of ``other`` it does not have.

    Parameters
    ----------
    idata, other : arviz.InferenceData or xarray.DataTree
    """
    for name in groups(other):
        if name not in groups(idata):
            add_group(idata, name, group(other, name))


def from_dict(data: dict, **kwargs):
    """A sampling result from ``{group: {variable: array (chain, draw, ...)}}``.

    Parameters
    ----------
    data : dict
        Group name -> {variable name -> ndarray of shape (chain, draw, ...)}.
    **kwargs
        ``coords`` and ``dims``, as ArviZ takes them.

    Returns
    -------
    idata : arviz.InferenceData (ArviZ 0.x) or xarray.DataTree (ArviZ 1)
    """
    import arviz as az

    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise TypeError("from_dict: expected a mapping of group names to mappings of variables")
    return az.from_dict(data, **kwargs) if ARVIZ_1 else az.from_dict(**data, **kwargs)


def with_constant_data(posterior: xr.Dataset, constant: dict):
    """A trace of ``posterior`` draws with a ``constant_data`` group, for ``pm.sample_posterior_predictive``.

    Given a bare posterior, PyMC takes every ``pm.Data`` as changed and redraws the variables that
    depend on one from their prior (PyMC 5) or refuses them as implicitly frozen (PyMC 6); with the
    data the posterior was sampled with, it draws only the observed variables.

    Parameters
    ----------
    posterior : xarray.Dataset
        Draws over (chain, draw, ...).
    constant : dict
        ``pm.Data`` name -> its value (ndarray).

    Returns
    -------
    arviz.InferenceData (ArviZ 0.x) or xarray.DataTree (ArviZ 1)
    """
    import arviz as az

    data = xr.Dataset({k: (tuple(f"{k}_dim_{i}" for i in range(np.ndim(v))), np.asarray(v)) for k, v in constant.items()})
    if ARVIZ_1:
        return xr.DataTree.from_dict({"posterior": posterior, "constant_data": data})
    return az.InferenceData(posterior=posterior, constant_data=data)


def dict_to_dataset(data: dict, coords=None, dims=None, sample_dims=("chain", "draw")) -> xr.Dataset:
    """A Dataset from ``{variable: array}``.

    Parameters
    ----------
    data : dict
        Variable name -> ndarray whose leading axes are ``sample_dims``.
    coords, dims : dict, optional
        As ArviZ takes them.
    sample_dims : tuple of str, default=("chain", "draw")
        The leading dimensions (``()`` for observed data).

    Returns
    -------
    ds : xarray.Dataset
    """
    import arviz as az

    if ARVIZ_1:
        return az.dict_to_dataset(data, coords=coords, dims=dims, sample_dims=list(sample_dims))
    return az.dict_to_dataset(data, coords=coords, dims=dims, default_dims=list(sample_dims))


def hdi(draws, prob: float) -> tuple[float, float]:
    """Highest-density interval holding ``prob`` of the draws.

    Parameters
    ----------
    draws : array-like of shape (n_draws,)
    prob : float
        In (0, 1).

    Returns
    -------
    low, high : float
    """
    import arviz as az

    x = np.asarray(draws, float)
    if x.ndim != 1 or x.size < 2 or not np.all(np.isfinite(x)):
        raise ValueError(f"hdi: expected a finite 1-D array of at least 2 draws, got shape {x.shape}")
    if not 0 < prob < 1:
        raise ValueError(f"hdi: prob must lie in (0, 1), got {prob}")
    lo, hi = az.hdi(x, prob=prob) if ARVIZ_1 else az.hdi(x, hdi_prob=prob)
    return float(lo), float(hi)


def psislw(log_weights) -> tuple[np.ndarray, np.ndarray]:
    """Pareto-smoothed importance log weights and the Pareto shape ``k``.

    Parameters
    ----------
    log_weights : array-like of shape (..., n_draws)
        Log importance weights along the last axis (not modified).

    Returns
    -------
    smoothed : ndarray of shape (..., n_draws)
    k : ndarray of shape (...)
        ``inf`` with fewer than 25 draws (a tail too short to fit), on either stack.
    """
    lw = np.array(log_weights, float)        # a copy: ArviZ 0.x smooths its input in place on some versions
    n = lw.shape[-1]
    if (np.floor(3 * np.sqrt(n)) if n > 225 else n // 5) < 5:
        # ArviZ 1's tail (S / 5 draws up to 225) is too short for the Pareto fit under 25 draws, where
        # it raises; ArviZ 0.x's tail rounds up and fits from 21. Both stacks answer as ArviZ 0.x
        # does for a short tail: k = inf and the weights normalized but not smoothed.
        from scipy.special import logsumexp

        return lw - logsumexp(lw, axis=-1, keepdims=True), np.full(lw.shape[:-1], np.inf)
    if ARVIZ_1:
        from arviz_stats.base import array_stats

        # ArviZ 1's array function takes the log-likelihood and smooths its negative (what LOO
        # weights by); ArviZ 0.x's takes the log weights themselves.
        return array_stats.psislw(-lw, axis=-1)
    import arviz as az

    return az.psislw(lw)


def pytensor_links_c() -> bool:
    """Whether PyTensor's default mode compiles C ops (PyTensor 2) rather than Numba code (PyTensor 3).

    Returns
    -------
    c : bool
        True when the default linker is a C/VM linker, False for the Numba (or another) linker.
    """
    from pytensor.compile.mode import get_default_mode
    from pytensor.link.vm import VMLinker

    return isinstance(get_default_mode().linker, VMLinker) and get_default_mode().linker.c_thunks


def nutpie_mass_matrix(low_rank: bool) -> dict:
    """nutpie's keyword for its mass matrix adaptation: low rank (``True``) or diagonal (``False``).

    nutpie 0.16.11 takes ``adaptation="low_rank"`` and deprecates ``low_rank_modified_mass_matrix``,
    which it maps to the same adaptation; nutpie 0.16.8 knows only the latter.

    Parameters
    ----------
    low_rank : bool

    Returns
    -------
    kwargs : dict
        One keyword argument for ``nutpie.sample`` (or ``pm.sample``'s ``nuts_sampler_kwargs``).
    """
    import inspect

    import nutpie

    if "adaptation" in inspect.signature(nutpie.sample).parameters:
        return {"adaptation": "low_rank" if low_rank else "diag"}
    return {"low_rank_modified_mass_matrix": bool(low_rank)}


def nutpie_compiled_model(**fields):
    """nutpie's ``CompiledPyMCModel`` from hand-compiled log-density functions (its own field names).

    ``shared_var_keys`` (nutpie >= 0.16.11: which ``pm.Data`` containers ``user_data`` carries) is
    empty when not given: the hand-written models carry their data in ``user_data`` themselves.

    Parameters
    ----------
    **fields
        The dataclass's fields by name.

    Returns
    -------
    model : nutpie.compile_pymc.CompiledPyMCModel
    """
    import dataclasses

    from nutpie.compile_pymc import CompiledPyMCModel

    if "shared_var_keys" in {f.name for f in dataclasses.fields(CompiledPyMCModel)}:
        fields.setdefault("shared_var_keys", {})
    return CompiledPyMCModel(**fields)

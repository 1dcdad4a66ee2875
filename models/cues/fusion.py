"""Fusion of social cues into the constraints (Eq. 3), for any set of cues.

At each time step ``t_j`` each cue is averaged over the demonstrations, their product (the cues
taken as independent) is the joint spotlight, and each object frame's GMR covariances shrink by it:

    Sigma'^(i)_j = Sigma^(i)_j (1 - alpha pbar^G_ij pbar^S_j),    alpha in [0, 1)

(the paper uses alpha = 0.5, so a covariance shrinks by at most a factor 2). The N-cue rule keeps
the product, ``w_ij = prod_c pbar^c_ij``, with one ``alpha``: Eq. 3 itself for gaze and speech; the
constant 1 (:data:`UNINFORMATIVE`) is its neutral element and changes no bit; an informative cue can
only lower the spotlight (docs/cues.md). A set's cues are its ``p_<name>`` variables
(:func:`cuebench.models.common.data.cue_names`), (demo, time, object) or (demo, time) for a cue common to
all objects, multiplied in the order of their names.

Cue traces recorded on a demonstration's own clock are put onto the set's rescaled time axis
(Table I's fixed duration) by :func:`resample_cues_to`, with the same linear time warp as the
trajectories (:func:`cuebench.models.common.data.rescale_time`).
"""
from __future__ import annotations

import numpy as np
import xarray as xr

from ..common.checks import as_float_array, check_probability, check_spd
# the set format names the cue traces (models/common/data.py); fusion's callers find those names here too
from ..common.data import CUE_DIMS, CUE_PREFIX, cue_names, cue_variable, is_cue_variable  # noqa: F401
from ..common.data import object_names, resample, rescale_time
from ..common.errors import CuebenchError

DEFAULT_ALPHA = 0.5
#: The constant trace that leaves the N-cue product (and so reproduction) unchanged.
UNINFORMATIVE = 1.0


def _check_traces(traces) -> dict:
    """``{label: float array}`` from a mapping or a sequence of traces; shapes agree on (demo, time)."""
    items = list(traces.items()) if isinstance(traces, dict) else [(f"cue {k}", v) for k, v in enumerate(traces)]
    if not items:
        raise CuebenchError("cues: no cue traces given")
    out = {}
    for label, v in items:
        out[label] = check_probability(as_float_array(v, str(label), ndim=(2, 3)), str(label))
        if 0 in out[label].shape:
            raise CuebenchError(f"{label}: empty array of shape {out[label].shape}")
    shapes = {k: v.shape for k, v in out.items()}
    if len({s[:2] for s in shapes.values()}) > 1:
        raise CuebenchError(f"cues: (demo, time) differ between the traces {shapes}")
    per_object = {s[2] for s in shapes.values() if len(s) == 3}
    if len(per_object) > 1:
        raise CuebenchError(f"cues: the per-object traces have different numbers of objects {shapes}")
    if not per_object:
        raise CuebenchError(f"cues: no per-object trace (demo, time, object) among {shapes}; the spotlight needs "
                            "the objects")
    return out


def joint_cue(*traces) -> np.ndarray:
    """Eq. 3's joint spotlight: the product over cues of each cue's mean over demonstrations.

    ``joint_cue(p_gaze, p_speech)`` is ``pbar^G_ij pbar^S_j``; more cues multiply in (the N-cue rule of
    this module).

    Parameters
    ----------
    *traces : ndarray of shape (demo, time, object) or (demo, time), or one dict of them
        Cue traces per demonstration, values in [0, 1]; at least one per object. A dict labels them
        (errors name the label).

    Returns
    -------
    joint : ndarray of shape (time, object)
        Mean over demonstrations of each cue, then their product (in the order given).
    """
    named = _check_traces(traces[0] if len(traces) == 1 and isinstance(traces[0], dict) else traces)
    return joint_of_means({k: v.mean(axis=0) for k, v in named.items()})


def joint_of_means(means) -> np.ndarray:
    """The N-cue product of cue means already averaged over demonstrations.

    Parameters
    ----------
    means : dict of ndarray of shape (time, object) or (time,)
        Each cue's mean over demonstrations (a (time,) cue applies to every object), in the order to multiply.

    Returns
    -------
    joint : ndarray of shape (time, object)
    """
    joint = None
    for m in means.values():
        m = m if m.ndim == 2 else m[:, None]
        joint = m if joint is None else joint * m
    if joint is None or joint.shape[1] == 1 and not any(np.ndim(m) == 2 for m in means.values()):
        raise CuebenchError("cues: no per-object cue mean (time, object) to multiply")
    return joint


def cue_product(traces) -> np.ndarray:
    """Each demonstration's product of its cues per object frame (the cue models' ``cue``).

    Parameters
    ----------
    traces : dict of ndarray of shape (demo, time, object) or (demo, time)
        As for :func:`joint_cue`.

    Returns
    -------
    cue : ndarray of shape (demo, object, time), in [0, 1]
    """
    named = _check_traces(traces)
    n_obj = next(v.shape[2] for v in named.values() if v.ndim == 3)
    cue = None
    for v in named.values():
        c = np.transpose(v, (0, 2, 1)) if v.ndim == 3 else v[:, None, :]
        cue = c if cue is None else cue * c
    n, _, T = cue.shape
    return np.clip(np.broadcast_to(cue, (n, n_obj, T)), 0.0, 1.0)


def check_alpha(alpha) -> float:
    """Check Eq. 3's cue weight.

    Parameters
    ----------
    alpha : float
        In [0, 1).

    Returns
    -------
    alpha : float

    Raises
    ------
    CuebenchError
        Not a scalar, not finite, or outside [0, 1).
    """
    a = float(as_float_array(alpha, "alpha", ndim=0))
    if not (0.0 <= a < 1.0):
        raise CuebenchError(f"alpha: must lie in [0, 1), got {a:.6g}")
    return a


def alpha_factor(joint, alpha: float = DEFAULT_ALPHA) -> np.ndarray:
    """Eq. 3's variance factor ``1 - alpha pbar^G pbar^S``.

    Parameters
    ----------
    joint : array-like of shape (time, object)
        Joint spotlight from :func:`joint_cue`, values in [0, 1].
    alpha : float, default=0.5
        Weight of the social cues, in [0, 1).

    Returns
    -------
    factor : ndarray of shape (object, time)
        In ``(1 - alpha, 1]``.
    """
    a = check_alpha(alpha)
    joint = check_probability(as_float_array(joint, "joint", ndim=2), "joint")
    return 1.0 - a * joint.T


def apply_alpha(covs, joint, alpha: float = DEFAULT_ALPHA) -> np.ndarray:
    """Cue-weighted covariances ``Sigma' = Sigma (1 - alpha pbar^G pbar^S)`` (Eq. 3).

    Parameters
    ----------
    covs : ndarray of shape (object, time, D, D)
        Each object frame's GMR covariances at every time step (SPD).
    joint : ndarray of shape (time, object)
        Joint spotlight from :func:`joint_cue`, values in [0, 1].
    alpha : float
        Weight of the social cues, in [0, 1). 0 leaves the covariances unchanged.

    Returns
    -------
    covs' : ndarray of shape (object, time, D, D)
    """
    factor = alpha_factor(joint, alpha)
    covs = check_spd(as_float_array(covs, "covs", ndim=4), "covs")
    if factor.shape != covs.shape[:2]:
        raise CuebenchError(f"joint: expected shape (time, object) = ({covs.shape[1]}, {covs.shape[0]}) to match "
                            f"covs {covs.shape}, got {factor.T.shape}")
    return covs * factor[:, :, None, None]


def _set_duration(ds: xr.Dataset) -> float:
    if "duration" in ds.attrs:
        return float(ds.attrs["duration"])
    return float(ds["time"].values[-1])


def resample_cues_to(ds: xr.Dataset, times_own, values, demo: int, t0: float = 0.0) -> np.ndarray:
    """Put a cue trace recorded on demonstration ``demo``'s own clock onto the set's time axis.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set (``cuebench.models.common.data`` format) with per-demo ``duration``.
    times_own : ndarray of shape (m,)
        Strictly increasing sample times on the demo's clock (s), ``t0`` = its start.
    values : ndarray of shape (m,) or (m, k)
        Cue values in [0, 1] at those times.
    demo : int
        Index of the demonstration along ``demo``.
    t0 : float
        Start of the demo's own clock (0 for traces that start with the recording).

    Returns
    -------
    ndarray of shape (time,) or (time, k)
        Linear interpolation on ``ds.time``: own time ``t`` maps to
        ``(t - t0) * set_duration / duration[demo]``; beyond the trace's first and
        last samples the end values are held.
    """
    if "duration" not in ds:
        raise CuebenchError("demonstration set: missing variable 'duration' (each demo's own duration)")
    n_demo = ds.sizes["demo"]
    if isinstance(demo, (bool, np.bool_)) or not isinstance(demo, (int, np.integer)) or not (0 <= demo < n_demo):
        raise CuebenchError(f"demo: expected an index in 0..{n_demo - 1}, got {demo!r}")
    t = as_float_array(times_own, "times_own", ndim=1, min_rows=2)
    if np.any(np.diff(t) <= 0):
        raise CuebenchError("times_own: sample times must be strictly increasing")
    v = check_probability(as_float_array(values, "values", ndim=(1, 2)), "values")
    if v.shape[0] != t.size:
        raise CuebenchError(f"values: {v.shape[0]} samples for {t.size} times")
    own_duration = float(ds["duration"].values[demo])
    if not own_duration > 0:
        raise CuebenchError(f"duration of demo {demo}: must be positive, got {own_duration}")
    t_resc = rescale_time(t, float(t0), own_duration, _set_duration(ds))
    return resample(t_resc, v, np.asarray(ds["time"].values, float))


def set_cue_traces(ds: xr.Dataset, objects=None) -> dict:
    """The cue traces of an annotated demonstration set, by cue name (:func:`cue_names`).

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set with at least one cue trace per object (``p_gaze``).
    objects : sequence of str, optional
        Object order (default: the set's).

    Returns
    -------
    dict of cue name -> ndarray of shape (demo, time, object) or (demo, time)
        Values checked in [0, 1]; per-object traces with their columns in ``objects`` order.
    """
    names = cue_names(ds)
    if not names:
        raise CuebenchError("demonstration set: no cue traces (variables p_<cue>: annotate the set first, "
                            "e.g. cuebench.sim.teacher.cues.annotate)")
    out = {}
    for name in names:
        var = ds[cue_variable(name)]
        if "object" not in var.dims:
            out[name] = check_probability(var.transpose("demo", "time").values, cue_variable(name))
            continue
        var = var.transpose("demo", "time", "object")
        stored = [str(o) for o in var["object"].values] if "object" in var.coords else object_names(ds)
        wanted = list(objects) if objects is not None else stored
        missing = [o for o in wanted if o not in stored]
        if missing:
            raise CuebenchError(f"objects: {missing} have no {name} trace (the set has {stored})")
        out[name] = check_probability(var.values[..., [stored.index(o) for o in wanted]], cue_variable(name))
    if not any(v.ndim == 3 for v in out.values()):
        raise CuebenchError(f"demonstration set: cue traces {[cue_variable(n) for n in names]} but none per object "
                            "(demo, time, object), e.g. p_gaze")
    return out


def _require(ds: xr.Dataset, cues) -> None:
    """A clear error when a set lacks a cue trace a caller needs."""
    for name in cues or ():
        if cue_variable(name) not in ds:
            raise CuebenchError(f"demonstration set: missing cue trace '{cue_variable(name)}' (annotate the set "
                                "first, e.g. cuebench.sim.teacher.cues.annotate)")


def cue_traces(ds: xr.Dataset, objects=None, require=None) -> tuple[dict, np.ndarray]:
    """The cue traces of an annotated demonstration set and their product per demonstration.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set with cue traces (:func:`cue_names`).
    objects : sequence of str, optional
        Object order (default: the set's).
    require : sequence of str, optional
        Cue names the set must carry (e.g. ``("gaze", "speech")``).

    Returns
    -------
    traces : dict of cue name -> ndarray (:func:`set_cue_traces`)
    cue : ndarray of shape (demo, object, time)
        Each demonstration's joint cue per object frame (:func:`cue_product`), in [0, 1].
    """
    _require(ds, require)
    traces = set_cue_traces(ds, objects)
    return traces, cue_product(traces)


def joint_cue_of_set(ds: xr.Dataset, require=None) -> xr.DataArray:
    """Eq. 3's joint spotlight from the cue traces a set carries (the N-cue product).

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set with cue traces, e.g. ``p_gaze`` (demo, time, object) and ``p_speech`` (demo, time).
    require : sequence of str, optional
        Cue names the set must carry.

    Returns
    -------
    joint : xarray.DataArray of dims (time, object)
        ``object`` labelled by name, so a caller picks an object frame's row by name:
        ``joint.sel(object="cube")``.
    """
    _require(ds, require)
    traces = set_cue_traces(ds)
    first = next(cue_variable(n) for n, v in traces.items() if v.ndim == 3)
    objects = ds[first]["object"].values if "object" in ds[first].coords else np.array(object_names(ds))
    return xr.DataArray(joint_cue(traces), dims=("time", "object"),
                        coords={"time": ds["time"].values, "object": objects}, name="joint_cue")

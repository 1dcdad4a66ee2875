"""The pointing cue: Table II's cone-and-ellipse saliency with the ray of the teacher's pointing arm.

Pointing comes from the set's traces ``pointing_position`` (the pointing shoulder) and
``pointing_direction`` (unit shoulder-to-fingertip ray), (demo, time, space), robot frame, as
:mod:`cuebench.sim.teacher.pointing_motion` records them: the free hand points at the cylinder
before the grasp and at the cube before the release, and hangs at the teacher's side otherwise.
Each step's cone around the ray (half angle ``half_angle``) is cut by the table plane (the gaze
cue's :func:`~cuebench.sim.teacher.cue_sources.gaze.table_height`) and Eq. 1 gives each object's
share, ``L_i / sum_n L_n`` (:func:`cuebench.models.cues.gaze.saliency`).

A hanging arm points at nothing, yet its ray still meets the (unbounded) table plane near the
teacher's feet, where Eq. 1 would pick the nearer object. So the share is weighted by how raised
the arm is: ``raised = clip((angle - rest_angle[0]) / (rest_angle[1] - rest_angle[0]), 0, 1)``
with ``angle`` the ray's angle from straight down (the resting arm hangs within about 9 degrees
of it; aimed at the objects it is 50-70 degrees from it), and
``p^P_ij = raised_j * L_ij / sum_n L_nj``. At rest the trace is 0: like the speech cue between
stressed words, it marks no object and no time step (in Eq. 3's product, no spotlight).
Cuts that are no ellipse ahead of the shoulder give 0.

``pointing_error``: ``None``; a float ``s`` = independent angular noise of ``s`` radians
(standard deviation per axis) on the ray at every step (stream :data:`STREAM`); ``"swap"`` = the
saliency columns reversed after the fact (the wrong object each time).

The default half angle, 5 degrees, and the raised band, 20-35 degrees from straight down, are
choices (the paper has no pointing).
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from cuebench.models.cues import gaze
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.data import object_names
from cuebench.models.common.errors import CuebenchError

from cuebench.sim.teacher.cue_sources.base import Traces
from cuebench.sim.teacher.cue_sources.gaze import table_height

NAME = "pointing"
DIMS = ("demo", "time", "object")
STREAM = 2
SET_ATTRS = ("pointing_error",)
EXTRA_VARS = ()
RAYS = ("pointing_position", "pointing_direction")

DEFAULT_HALF_ANGLE = float(np.deg2rad(5.0))
DEFAULT_REST_ANGLE = (float(np.deg2rad(20.0)), float(np.deg2rad(35.0)))
PARAMETERS = {"half_angle": DEFAULT_HALF_ANGLE, "rest_angle": DEFAULT_REST_ANGLE, "pointing_error": None}


def raised(direction, rest_angle=DEFAULT_REST_ANGLE) -> np.ndarray:
    """How raised the pointing arm is, in [0, 1], from its rays ``direction`` (..., 3) (module docstring)."""
    lo, hi = (float(a) for a in rest_angle)
    if not 0.0 <= lo < hi <= np.pi:
        raise CuebenchError(f"rest_angle: need 0 <= low < high <= pi radians, got {rest_angle}")
    d = np.asarray(direction, float)
    cos_down = -d[..., 2] / np.linalg.norm(d, axis=-1)
    angle = np.arccos(np.clip(cos_down, -1.0, 1.0))
    return np.clip((angle - lo) / (hi - lo), 0.0, 1.0)


def _perturb(d, sigma, rng):
    """Each unit ray turned by N(0, sigma) rad about two axes perpendicular to it."""
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    a = np.where(np.abs(d[:, 2:]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d, e1)
    w = rng.normal(0.0, sigma, size=(d.shape[0], 2))
    return d + np.tan(w[:, :1]) * e1 + np.tan(w[:, 1:]) * e2


def _check(ds, pointing_error):
    for name in RAYS:
        if name not in ds:
            raise CuebenchError(f"demonstration set: missing trace '{name}' (demo, time, space) needed for pointing "
                                "(the teacher's pointing arm)")
        if set(ds[name].dims) != {"demo", "time", "space"}:
            raise CuebenchError(f"demonstration set: '{name}' has dims {ds[name].dims}, expected (demo, time, space)")
    if pointing_error is None or (isinstance(pointing_error, str) and pointing_error == "swap"):
        return pointing_error
    if isinstance(pointing_error, str):
        raise CuebenchError(f"pointing_error: expected None, 'swap' or an angle in radians, got {pointing_error!r}")
    s = float(as_float_array(pointing_error, "pointing_error", ndim=0))
    if s < 0:
        raise CuebenchError(f"pointing_error: angular noise must be >= 0 rad, got {s}")
    return s


def pointing_traces(ds: xr.Dataset, half_angle: float = DEFAULT_HALF_ANGLE, rest_angle=DEFAULT_REST_ANGLE,
                    pointing_error=None, rng=None) -> np.ndarray:
    """Pointing saliency of every demonstration, ``(demo, time, object)`` in [0, 1] (module docstring)."""
    pointing_error = _check(ds, pointing_error)
    rng = np.random.default_rng(rng)
    names = object_names(ds)
    origin, axes = gaze.table_plane(table_height(ds))
    shoulder = ds["pointing_position"].transpose("demo", "time", "space").values
    ray = ds["pointing_direction"].transpose("demo", "time", "space").values
    objs = np.stack([ds[f"position_{o}"].transpose("demo", "space").values for o in names], axis=1)
    p = np.empty(ray.shape[:2] + (len(names),))
    for k in range(ray.shape[0]):            # per demonstration: its own object positions
        d = ray[k]
        if isinstance(pointing_error, float) and pointing_error > 0:
            d = _perturb(d, pointing_error, rng)
        try:
            share = gaze.saliency(shoulder[k], d, half_angle, origin, axes, objs[k], on_degenerate="zero")
        except CuebenchError as exc:
            raise CuebenchError(f"demo {k}: {exc}") from None
        p[k] = raised(d, rest_angle)[:, None] * share
    if pointing_error == "swap":
        p = p[:, :, ::-1]
    return p


def traces(ds: xr.Dataset, seed: int = 0, half_angle: float = DEFAULT_HALF_ANGLE, rest_angle=DEFAULT_REST_ANGLE,
           pointing_error=None):
    """Pointing saliency of every object with its parameters.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set with ``pointing_position``, ``pointing_direction`` (demo, time, space).
    seed : int
        Seeds the angular noise of ``pointing_error`` (stream :data:`STREAM`).
    half_angle : float
        Half angle of the cone around the pointing ray, radians (default 5 degrees).
    rest_angle : (float, float)
        Angles from straight down (radians) between which the arm counts as being raised.
    pointing_error : None, float or "swap"
        Error model (module docstring).

    Returns
    -------
    cuebench.sim.teacher.cue_sources.Traces
        ``values`` (demo, time, object) in [0, 1].
    """
    half_angle = float(as_float_array(half_angle, "half_angle", ndim=0))
    rest = tuple(float(a) for a in as_float_array(rest_angle, "rest_angle", shape=(2,)))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), STREAM]))
    p = pointing_traces(ds, half_angle, rest, pointing_error, rng)
    return Traces(p, attrs=dict(long_name="pointing saliency (Table II's cone on the pointing ray)",
                                half_angle=half_angle, rest_angle=list(rest)),
                  set_attrs={"table_height": table_height(ds),
                             "pointing_error": "none" if pointing_error is None else str(pointing_error)})

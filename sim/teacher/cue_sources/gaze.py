"""The gaze cue: Table II's cone of vision from the teacher's head, cut by the table (Eq. 1).

Gaze comes from the set's traces ``head_position`` and ``head_direction``
(demo, time, space; world frame) and each demonstration's initial object
positions ``position_<obj>``. The cone of vision is cut by the table plane
``z = table_height``: the set's ``attrs["table_height"]`` when present, else
``attrs["table_z"]`` (what :mod:`cuebench.sim.teacher.demonstrator` writes), else the lowest ``z`` of any
object position in the set (objects rest on the table, so this is the table
top, or at most an object's half height above it: saliency compares objects in
plane coordinates, which do not depend on that height, but the ellipse then
shrinks in proportion to the head's height over the plane). Steps whose cut is
not an ellipse ahead of the head (looking up, grazing the table) get the uniform
saliency of :mod:`cuebench.models.cues.gaze` (or 0 with ``on_degenerate="zero"``).

The default half angle, 5 degrees, is a choice (the paper gives none): in the
HOAP-3 scene of :mod:`cuebench.sim.teacher.demonstrator` (head about 0.3 m above the table, objects
7-16 cm apart) the attended object then gets a mean saliency of about 0.98
(0.78-0.83 at 10 degrees, 0.59 at 20), measured on an expert set (seed 1).

``angular_noise``: ``s`` = independent angular noise of ``s`` radians (standard deviation
per axis) on the head direction at every step (0: none). Wrong gaze is a session's cue fault
(:mod:`cuebench.sim.teacher.faults`): the teacher looking at the other object is in the head
traces themselves, a uniform saliency is applied by :func:`cuebench.sim.teacher.cues.annotate`.

Its trace ``p_gaze`` (demo, time, object) comes with ``gaze_flag`` (demo, time), the
:mod:`cuebench.models.cues.gaze` flag of each step (0 = elliptical cut).
"""
from __future__ import annotations

import numpy as np
import xarray as xr
from cuebench.models.cues import gaze
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.data import object_names
from cuebench.models.common.errors import CuebenchError

from cuebench.sim.teacher.cue_sources.base import Traces

NAME = "gaze"
DIMS = ("demo", "time", "object")
STREAM = 0
SET_ATTRS = ("gaze_angular_noise",)
EXTRA_VARS = ("gaze_flag",)

DEFAULT_HALF_ANGLE = float(np.deg2rad(5.0))


def table_height(ds: xr.Dataset) -> float:
    """Height of the table plane: ``attrs['table_height']`` or ``attrs['table_z']``, else the lowest object ``z``."""
    for key in ("table_height", "table_z"):
        if key in ds.attrs:
            return float(as_float_array(ds.attrs[key], f"attrs {key}", ndim=0))
    return float(min(ds[f"position_{o}"].sel(space="z").min() for o in object_names(ds)))


def _perturb(direction, sigma, rng):
    """Rotate each unit direction by small random angles (sd ``sigma`` rad about two perpendicular axes)."""
    d = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    a = np.where(np.abs(d[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d, e1)
    w = rng.normal(0.0, sigma, size=(d.shape[0], 2))
    return d + np.tan(w[:, :1]) * e1 + np.tan(w[:, 1:]) * e2


def _check_angular_noise(angular_noise) -> float:
    if isinstance(angular_noise, str):
        raise CuebenchError(f"angular_noise: expected an angle in radians, got {angular_noise!r}")
    s = float(as_float_array(angular_noise, "angular_noise", ndim=0))
    if s < 0:
        raise CuebenchError(f"angular_noise: must be >= 0 rad, got {s}")
    return s


def gaze_traces(ds: xr.Dataset, half_angle: float = DEFAULT_HALF_ANGLE, angular_noise: float = 0.0, rng=None,
                on_degenerate: str = "uniform"):
    """Gaze saliency of every demonstration: ``(p (demo, time, object), flags (demo, time))``."""
    for name in ("head_position", "head_direction"):
        if name not in ds:
            raise CuebenchError(f"demonstration set: missing trace '{name}' (demo, time, space) needed for gaze")
        if set(ds[name].dims) != {"demo", "time", "space"}:
            raise CuebenchError(f"demonstration set: '{name}' has dims {ds[name].dims}, expected (demo, time, space)")
    angular_noise = _check_angular_noise(angular_noise)
    rng = np.random.default_rng(rng)
    names = object_names(ds)
    origin, axes = gaze.table_plane(table_height(ds))
    head = ds["head_position"].transpose("demo", "time", "space").values
    look = ds["head_direction"].transpose("demo", "time", "space").values
    objs = np.stack([ds[f"position_{o}"].transpose("demo", "space").values for o in names], axis=1)
    n_demo, n_t = head.shape[:2]
    p = np.empty((n_demo, n_t, len(names)))
    flags = np.empty((n_demo, n_t), dtype=np.int8)
    for k in range(n_demo):                    # per demonstration: its own object positions
        d = look[k]
        if angular_noise > 0:
            d = _perturb(d, angular_noise, rng)
        try:
            p[k], flags[k] = gaze.saliency(head[k], d, half_angle, origin, axes, objs[k],
                                           on_degenerate=on_degenerate, return_flags=True)
        except CuebenchError as exc:
            raise CuebenchError(f"demo {k}: {exc}") from None
    return p, flags


PARAMETERS = {"half_angle": DEFAULT_HALF_ANGLE, "angular_noise": 0.0, "on_degenerate": "uniform"}


def traces(ds: xr.Dataset, seed: int = 0, half_angle: float = DEFAULT_HALF_ANGLE, angular_noise: float = 0.0,
           on_degenerate: str = "uniform"):
    """Gaze saliency of every object (Eq. 1) with its parameters, flags and the table height.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set with ``head_position``, ``head_direction`` (demo, time, space).
    seed : int
        Seeds the angular noise (stream :data:`STREAM`).
    half_angle : float
        Cone of vision half angle, radians (default 5 degrees).
    angular_noise : float
        Standard deviation (rad, per axis) of noise on the head direction (module docstring).
    on_degenerate : {"uniform", "zero"}
        Saliency on steps whose cut is not an ellipse ahead of the head
        (:func:`cuebench.models.cues.gaze.saliency`): ``1/M`` per object, or 0 (no spotlight).

    Returns
    -------
    cuebench.sim.teacher.cue_sources.Traces
        ``values`` (demo, time, object) in [0, 1].
    """
    half_angle = float(as_float_array(half_angle, "half_angle", ndim=0))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), STREAM]))
    p, flags = gaze_traces(ds, half_angle, angular_noise, rng, on_degenerate)
    flag_attrs = dict(long_name="gaze cut flag", flag_values=np.arange(len(gaze.FLAG_NAMES)),
                      flag_meanings=" ".join(gaze.FLAG_NAMES))
    return Traces(p, attrs=dict(long_name="gaze saliency (Eq. 1)", half_angle=half_angle, on_degenerate=on_degenerate),
                  extra={"gaze_flag": (("demo", "time"), flags, flag_attrs)},
                  set_attrs={"table_height": table_height(ds),
                             "gaze_angular_noise": _check_angular_noise(angular_noise)})

"""Demonstration sets as xarray Datasets, and Table I's rescaling to a fixed duration.

A set has dims ``demo``, ``time`` (every demonstration resampled onto one axis of ``n_steps``
points over ``duration`` s, Table I), ``space`` (x, y, z) and optionally ``joint``, ``object``;
variables ``hand``, ``gripper``, ``position_<obj>``, ``yaw_<obj>``, grasp and release times, and
optional cue traces ``p_<cue>`` (:func:`cue_variable`): (demo, time, object) for a cue that tells the
objects apart, like ``p_gaze`` (Eq. 1), or (demo, time), like ``p_speech`` (Eq. 2)
(:func:`validate_demo_set` checks them; :mod:`cuebench.models.cues.fusion` fuses them).
Files are NetCDF (h5netcdf engine), written atomically.
"""
from __future__ import annotations

import contextlib
import gc
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from .checks import as_float_array
from .errors import CuebenchError
from .io import write_netcdf
from .limits import DEFAULT as DEFAULT_LIMITS
from .limits import Limits, check_set_sizes

SPACE = ("x", "y", "z")
JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_torsion", "elbow")
DEFAULT_STEPS = 200
DEFAULT_DURATION = 8.0
EVENTS = ("grasp_time", "release_time")


#: Prefix of a cue's trace in a demonstration set: cue ``gaze`` is the variable ``p_gaze``.
CUE_PREFIX = "p_"
_CUE_NAME = re.compile(r"^[a-z][a-z0-9]*$")
#: Dims of a cue trace: one column per object, or one value for all objects.
CUE_DIMS = (("demo", "time", "object"), ("demo", "time"))


def cue_variable(name: str) -> str:
    """The set variable of cue ``name``.

    Parameters
    ----------
    name : str
        A lower-case word (letters, then digits), e.g. ``"gaze"``.

    Returns
    -------
    variable : str
        ``p_<name>``, e.g. ``"p_gaze"``.
    """
    if not isinstance(name, str) or not _CUE_NAME.match(name):
        raise CuebenchError(f"cue name: expected a lower-case word (letters, then digits), got {name!r}")
    return CUE_PREFIX + name


def is_cue_variable(var: str) -> bool:
    """Whether a set variable's name is a cue trace's.

    Parameters
    ----------
    var : str
        A variable name.

    Returns
    -------
    bool
        ``var`` is ``p_<name>`` with ``name`` a cue name (:func:`cue_variable`).
    """
    return isinstance(var, str) and var.startswith(CUE_PREFIX) and bool(_CUE_NAME.match(var[len(CUE_PREFIX):]))


def cue_names(ds: xr.Dataset) -> tuple[str, ...]:
    """Names of the cue traces a set carries (its ``p_<name>`` variables), sorted.

    Parameters
    ----------
    ds : xarray.Dataset
        A demonstration set.

    Returns
    -------
    names : tuple of str
        E.g. ``("gaze", "speech")``; empty for a set without cue traces.

    Raises
    ------
    CuebenchError
        A cue trace whose dims are neither (demo, time, object) nor (demo, time).
    """
    names = []
    for var in ds.data_vars:
        if not is_cue_variable(str(var)):
            continue
        if set(ds[var].dims) not in [set(d) for d in CUE_DIMS]:
            raise CuebenchError(f"demonstration set: cue trace '{var}' has dims {ds[var].dims}, expected "
                                "(demo, time, object) or (demo, time)")
        names.append(str(var)[len(CUE_PREFIX):])
    return tuple(sorted(names))


@dataclass
class Recording:
    """One demonstration as recorded, on its own clock.

    Parameters
    ----------
    t : ndarray of shape (n,)
        Strictly increasing sample times (s), starting anywhere.
    hand : ndarray of shape (n, 3)
    joints : ndarray of shape (n, j), or None
        Joint angles (rad), optional; ``j`` columns named by ``joint_names``.
    gripper : ndarray of shape (n,)
    objects : dict name -> (position (3,), yaw)
    events : dict with ``grasp`` and ``release`` times on the recording's clock.
    traces : dict name -> ndarray of shape (n, ...) of further per-sample signals.
    joint_names : sequence of str, optional
        Names of the joint columns; default :data:`JOINTS` (the HOAP-3 arm) for 4 columns.
    """

    t: np.ndarray
    hand: np.ndarray
    joints: np.ndarray | None
    gripper: np.ndarray
    objects: dict
    events: dict
    traces: dict = field(default_factory=dict)
    joint_names: tuple | None = None

    def __post_init__(self):
        self.t = as_float_array(self.t, "t", ndim=1, min_rows=2)
        n = self.t.size
        if np.any(np.diff(self.t) <= 0):
            raise CuebenchError("t: sample times must be strictly increasing")
        self.hand = as_float_array(self.hand, "hand", shape=(n, 3))
        self._check_joints(n)
        self.gripper = as_float_array(self.gripper, "gripper", shape=(n,))
        if not self.objects:
            raise CuebenchError("objects: a demonstration needs at least one object")
        objs = {}
        for name, (pos, yaw) in self.objects.items():
            objs[str(name)] = (as_float_array(pos, f"position of {name}", shape=(3,)),
                               float(as_float_array(yaw, f"yaw of {name}", ndim=0)))
        self.objects = objs
        for key in ("grasp", "release"):
            if key not in self.events:
                raise CuebenchError(f"events: missing '{key}' time")
            v = float(self.events[key])
            if not (self.t[0] <= v <= self.t[-1]):
                raise CuebenchError(f"events: {key} time {v:.3f} s lies outside the recording")
        traces = {}
        for name, v in self.traces.items():
            arr = as_float_array(v, f"trace {name}")
            if arr.ndim == 0 or arr.shape[0] != n:
                raise CuebenchError(f"trace {name}: expected {n} samples along its first axis, got {arr.shape}")
            traces[name] = arr
        self.traces = traces

    def _check_joints(self, n):
        if self.joints is None:
            if self.joint_names:
                raise CuebenchError("joint_names given without joint angles")
            self.joint_names = ()
            return
        names = tuple(str(j) for j in (JOINTS if self.joint_names is None else self.joint_names))
        if not names or len(set(names)) != len(names):
            raise CuebenchError(f"joint_names: expected distinct names, got {list(names)}")
        self.joints = as_float_array(self.joints, "joints", shape=(n, len(names)))
        self.joint_names = names

    @property
    def duration(self) -> float:
        """The recording's own duration (s), last sample time minus first."""
        return float(self.t[-1] - self.t[0])


def rescale_time(t, t0: float, duration_own: float, duration: float) -> np.ndarray:
    """Map times on a recording's clock onto the rescaled axis [0, duration] (Table I).

    Parameters
    ----------
    t : float or array-like of shape (n,)
        Times on the recording's clock (s).
    t0 : float
        The recording's start on its clock.
    duration_own : float
        The recording's own duration (s), > 0.
    duration : float
        The set's fixed duration (s).

    Returns
    -------
    t_rescaled : ndarray of shape (n,) (0-d for a scalar ``t``)
        ``(t - t0) * duration / duration_own``.
    """
    return (np.asarray(t, dtype=float) - t0) * (duration / duration_own)


def resample(t_src, values, t_dst) -> np.ndarray:
    """Linear interpolation from ``t_src`` onto ``t_dst``, vectorized over trailing axes.

    Beyond the ends of ``t_src`` the end values are held. When ``t_dst`` equals ``t_src`` (to 1e-6
    of its smallest step) the values are copied unchanged.

    Parameters
    ----------
    t_src : array-like of shape (n,)
        Increasing sample times.
    values : array-like of shape (n, ...)
    t_dst : array-like of shape (m,)

    Returns
    -------
    resampled : ndarray of shape (m, ...)
    """
    t_src = np.asarray(t_src, float)
    values = np.asarray(values, float)
    t_dst = np.asarray(t_dst, float)
    if t_src.shape == t_dst.shape and t_dst.size > 1 and \
            np.abs(t_src - t_dst).max() <= 1e-6 * np.diff(t_dst).min():
        return values.copy()  # already on the axis (e.g. a set written out and read back): no interpolation
    flat = values.reshape(values.shape[0], -1)
    idx = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, t_src.size - 2)
    w = np.clip((t_dst - t_src[idx]) / (t_src[idx + 1] - t_src[idx]), 0.0, 1.0)[:, None]
    out = flat[idx] * (1 - w) + flat[idx + 1] * w
    return out.reshape((len(t_dst),) + values.shape[1:])


def time_axis(n_steps: int = DEFAULT_STEPS, duration: float = DEFAULT_DURATION) -> np.ndarray:
    """The set's time axis: ``n_steps`` points evenly spread over [0, duration].

    Parameters
    ----------
    n_steps : int, default=200
        >= 2.
    duration : float, default=8.0
        Seconds, > 0.

    Returns
    -------
    t : ndarray of shape (n_steps,)
    """
    if int(n_steps) < 2:
        raise CuebenchError(f"n_steps: need at least 2 time steps, got {n_steps}")
    if not np.isfinite(duration) or duration <= 0:
        raise CuebenchError(f"duration: must be a positive number of seconds, got {duration}")
    return np.linspace(0.0, float(duration), int(n_steps))


def build_demo_set(recordings, n_steps: int = DEFAULT_STEPS, duration: float = DEFAULT_DURATION,
                   attrs: dict | None = None) -> xr.Dataset:
    """Rescale each :class:`Recording` to ``duration`` s on ``n_steps`` samples and stack them.

    Event times (grasp, release) are mapped by the same linear time warp.

    Parameters
    ----------
    recordings : iterable of Recording
        At least one; all with the same objects, joint names and traces.
    n_steps : int, default=200
    duration : float, default=8.0
    attrs : dict, optional
        Extra attributes of the set.

    Returns
    -------
    ds : xarray.Dataset
        A validated demonstration set (module docstring; :func:`validate_demo_set`).
    """
    recordings = list(recordings)
    if not recordings:
        raise CuebenchError("recordings: need at least one demonstration")
    tt = time_axis(n_steps, duration)
    names = list(recordings[0].objects)
    for i, rec in enumerate(recordings):
        if list(rec.objects) != names:
            raise CuebenchError(f"demonstration {i}: objects {list(rec.objects)} differ from {names}")
        if rec.joint_names != recordings[0].joint_names:
            raise CuebenchError(f"demonstration {i}: joints {list(rec.joint_names)} differ from "
                                f"{list(recordings[0].joint_names)}")
        if set(rec.traces) != set(recordings[0].traces):
            raise CuebenchError(f"demonstration {i}: traces {sorted(rec.traces)} differ from {sorted(recordings[0].traces)}")
    per = []
    for rec in recordings:
        own = rescale_time(rec.t, rec.t[0], rec.duration, duration)
        per.append(dict(
            hand=resample(own, rec.hand, tt),
            joints=None if rec.joints is None else resample(own, rec.joints, tt),
            gripper=resample(own, rec.gripper, tt),
            traces={k: resample(own, v, tt) for k, v in rec.traces.items()},
            grasp=rescale_time(rec.events["grasp"], rec.t[0], rec.duration, duration),
            release=rescale_time(rec.events["release"], rec.t[0], rec.duration, duration),
        ))
    data = {
        "hand": (("demo", "time", "space"), np.stack([p["hand"] for p in per])),
        "gripper": (("demo", "time"), np.stack([p["gripper"] for p in per])),
        "grasp_time": ("demo", np.array([float(p["grasp"]) for p in per])),
        "release_time": ("demo", np.array([float(p["release"]) for p in per])),
        "duration": ("demo", np.array([r.duration for r in recordings])),
    }
    if recordings[0].joint_names:
        data["joints"] = (("demo", "time", "joint"), np.stack([p["joints"] for p in per]))
    for name in names:
        data[f"position_{name}"] = (("demo", "space"), np.stack([r.objects[name][0] for r in recordings]))
        data[f"yaw_{name}"] = ("demo", np.array([r.objects[name][1] for r in recordings]))
    for k in recordings[0].traces:
        arr = np.stack([p["traces"][k] for p in per])
        extra = tuple(f"{k}_dim{i}" for i in range(arr.ndim - 2))
        if is_cue_variable(k) and arr.ndim == 3:  # a per-object cue trace, e.g. p_gaze (Eq. 1)
            if arr.shape[2] != len(names):
                raise CuebenchError(f"trace {k}: expected one column per object {names}, got {arr.shape[2:]}")
            extra = ("object",)
        elif arr.ndim == 3 and arr.shape[2] == 3:
            extra = ("space",)
        data[k] = (("demo", "time") + extra, arr)
    coords = {"demo": np.arange(len(recordings)), "time": tt, "space": list(SPACE)}
    if recordings[0].joint_names:
        coords["joint"] = list(recordings[0].joint_names)
    if any(is_cue_variable(k) and np.ndim(v) == 2 for k, v in recordings[0].traces.items()):
        coords["object"] = names
    ds = xr.Dataset(data, coords=coords)
    ds["time"].attrs.update(units="s", long_name="rescaled time (Table I)")
    ds.attrs.update({"objects": " ".join(names), "n_steps": int(n_steps), "duration": float(duration),
                     **(attrs or {})})
    return validate_demo_set(ds)


def object_names(ds: xr.Dataset) -> list[str]:
    """Objects of a set, in the order stored in ``attrs['objects']`` (else by variable name).

    Parameters
    ----------
    ds : xarray.Dataset

    Returns
    -------
    names : list of str
    """
    if "objects" in ds.attrs:
        return str(ds.attrs["objects"]).split()
    return sorted(v[len("position_"):] for v in ds.data_vars if str(v).startswith("position_"))


def validate_demo_set(ds, min_demos: int = 1) -> xr.Dataset:
    """Check dims, variables, finiteness and time monotonicity of a demonstration set.

    Parameters
    ----------
    ds : xarray.Dataset
    min_demos : int, default=1
        Fewest demonstrations accepted.

    Returns
    -------
    ds : xarray.Dataset
        The same object.

    Raises
    ------
    CuebenchError
        Naming the first problem found.
    """
    if not isinstance(ds, xr.Dataset):
        raise CuebenchError(f"demonstration set: expected an xarray Dataset, got {type(ds).__name__}")
    for dim in ("demo", "time"):
        if dim not in ds.dims:
            raise CuebenchError(f"demonstration set: missing dimension '{dim}'")
    if ds.sizes["demo"] < min_demos:
        raise CuebenchError(f"demonstration set: {ds.sizes['demo']} demonstration(s), need at least {min_demos}")
    if ds.sizes["time"] < 2:
        raise CuebenchError("demonstration set: need at least 2 time steps")
    t = np.asarray(ds["time"].values, float)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise CuebenchError("demonstration set: time coordinate must be finite and strictly increasing")
    need = {"hand": ("demo", "time", "space"), "gripper": ("demo", "time")}
    for name, dims in need.items():
        if name not in ds:
            raise CuebenchError(f"demonstration set: missing variable '{name}'")
        if tuple(ds[name].dims) != dims:
            raise CuebenchError(f"demonstration set: '{name}' has dims {ds[name].dims}, expected {dims}")
    if "joints" in ds and tuple(ds["joints"].dims) != ("demo", "time", "joint"):
        raise CuebenchError(f"demonstration set: 'joints' has dims {ds['joints'].dims}, expected ('demo', 'time', 'joint')")
    if ds.sizes.get("space") != 3:
        raise CuebenchError("demonstration set: 'space' must have 3 entries (x, y, z)")
    names = object_names(ds)
    if not names:
        raise CuebenchError("demonstration set: no object positions (variables 'position_<object>')")
    for name in names:
        if f"position_{name}" not in ds:
            raise CuebenchError(f"demonstration set: missing variable 'position_{name}'")
    for name, var in ds.data_vars.items():
        if np.issubdtype(var.dtype, np.number) and not np.all(np.isfinite(var.values)):
            raise CuebenchError(f"demonstration set: variable '{name}' contains NaN or inf")
    if "p_gaze" in ds and "object" not in ds["p_gaze"].dims:
        raise CuebenchError("demonstration set: 'p_gaze' needs an 'object' dimension")
    cue_names(ds)   # every cue trace is (demo, time, object) or (demo, time)
    return ds


@contextlib.contextmanager
def _quiet_half_open_files():
    """Drop the finaliser error of an h5netcdf file whose opening failed.

    h5netcdf leaves a half-built ``File`` behind when a corrupt file fails to open; collecting it
    raises in ``__del__`` and Python prints that as a traceback ("Exception ignored in ...")
    after the one-line error. Other unraisable errors go to the hook as before.
    """
    previous = sys.unraisablehook

    def hook(unraisable):
        where = f"{getattr(unraisable.object, '__module__', '')} {type(unraisable.object).__module__}"
        if "h5netcdf" not in where:
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


def load_demo_set(path, min_demos: int = 1, limits: Limits = DEFAULT_LIMITS) -> xr.Dataset:
    """Open a demonstration set from NetCDF, load it into memory and validate it.

    The sizes the file declares (demonstrations, time steps, joints, objects, audio, values) are
    checked against ``limits`` before any value is read.

    Parameters
    ----------
    path : str or Path
    min_demos : int, default=1
    limits : Limits, default=DEFAULT_LIMITS
        Largest sizes accepted (:class:`cuebench.models.common.limits.Limits`).

    Returns
    -------
    ds : xarray.Dataset

    Raises
    ------
    CuebenchError
        Missing or unreadable file, an invalid set, or a declared size over a limit.
    """
    path = Path(path)
    if not path.is_file():
        raise CuebenchError(f"{path}: no such file")
    failure = None
    with _quiet_half_open_files():
        try:
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                _check_declared_sizes(ds, path.name, limits)
                ds = ds.load()
        except CuebenchError:
            raise
        except Exception as exc:  # h5py/netCDF raise many types for a corrupt file
            failure = f"{type(exc).__name__}: {exc}"
        gc.collect()   # the failed open's objects go now, under the filter
    if failure is not None:
        raise CuebenchError(f"{path}: not a readable NetCDF demonstration set ({failure})")
    return validate_demo_set(ds, min_demos=min_demos)


def _check_declared_sizes(ds: xr.Dataset, name: str, limits: Limits) -> None:
    """Sizes of a lazily opened set against ``limits``: shapes come from the header, no value is read."""
    try:
        rate = float(ds["audio"].attrs.get("rate", 16000)) if "audio" in ds.variables else 16000.0
    except (TypeError, ValueError):
        rate = 16000.0   # validate_demo_set and the cue readers judge the attribute itself
    n_values = sum(int(v.size) for v in ds.variables.values())
    check_set_sizes(dict(ds.sizes), len(object_names(ds)), n_values, name, limits,
                    audio_rate=rate if np.isfinite(rate) and rate > 0 else 16000.0)


def save_demo_set(ds: xr.Dataset, path) -> Path:
    """Validate a demonstration set and write it atomically as NetCDF.

    Parameters
    ----------
    ds : xarray.Dataset
    path : str or Path

    Returns
    -------
    path : Path
    """
    validate_demo_set(ds)
    return write_netcdf(ds, path)


def select_demos(ds: xr.Dataset, idx) -> xr.Dataset:
    """A subset of demonstrations (renumbered), e.g. the first n for incremental studies.

    Parameters
    ----------
    ds : xarray.Dataset
    idx : sequence of int
        Demonstration indices, in the order wanted.

    Returns
    -------
    subset : xarray.Dataset
    """
    out = ds.isel(demo=list(idx))
    return out.assign_coords(demo=np.arange(out.sizes["demo"]))


def concat_demo_sets(sets) -> xr.Dataset:
    """Stack demonstration sets along ``demo`` (renumbered).

    Parameters
    ----------
    sets : iterable of xarray.Dataset
        At least one, all on the same time axis.

    Returns
    -------
    ds : xarray.Dataset
        Validated.
    """
    sets = list(sets)
    if not sets:
        raise CuebenchError("concat_demo_sets: nothing to concatenate")
    for s in sets[1:]:
        if not np.allclose(s["time"].values, sets[0]["time"].values):
            raise CuebenchError("concat_demo_sets: sets have different time axes; rescale them to one duration first")
    out = xr.concat(sets, dim="demo")
    return validate_demo_set(out.assign_coords(demo=np.arange(out.sizes["demo"])))

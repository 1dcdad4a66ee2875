"""Movement-primitive peers of the object-frame GMM/GMR skill: contextual and via-point ProMPs, segmented DMPs.

Each learns from a demonstration set (:mod:`cuebench.models.common.data`) and the new object poses only, never
from the cue traces, and returns a :class:`cuebench.models.mixtures.skill.Generalization`. Built on the
``movement-primitives`` package and ``gmr``: ProMPs after Paraschos et al. (NIPS 2013), DMPs after
Ijspeert et al. (Neural Computation 25, 2013) with the smooth goal scaling of Pastor et al. (ICRA 2009).
How each is set up and how its hyperparameters were chosen: docs/peer-methods.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr
from gmr import MVN
from movement_primitives.dmp import DMP
from movement_primitives.promp import ProMP

from ..common.checks import as_float_array
from ..common.data import object_names, resample, validate_demo_set
from ..common.errors import CuebenchError
from .frames import Frame
from .skill import Generalization

EVENTS = ("grasp", "release")
#: Which object matters at which event, from the task's definition; only ``promp-oracle`` is told it.
ORACLE_ATTACHMENT = {"grasp": "cylinder", "release": "cube"}
#: The gripper command's level that marks grasp (rising) and release (falling).
GRIPPER_THRESHOLD = 0.5
#: Standard deviation (m) of the fixed isotropic covariance a DMP path carries: a DMP has no
#: distribution over paths, and the Jacobian IK needs some weight per time step.
DMP_STD = 0.005
#: Covariance floor (m^2) added to a via-point's demonstrated spread, so an event the demonstrations
#: repeat exactly still gives an invertible observation term.
VIA_FLOOR = 1e-8


def _check_positive(value, name, integer=False, least=0.0):
    ok_type = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    if isinstance(value, bool) or not isinstance(value, ok_type) or not np.isfinite(value) or value <= least:
        kind = "an integer" if integer else "a finite number"
        raise CuebenchError(f"{name}: expected {kind} > {least:g}, got {value!r}")
    return int(value) if integer else float(value)


def gripper_events(gripper, times, threshold: float = GRIPPER_THRESHOLD):
    """Grasp and release time of each demonstration from its gripper command.

    The grasp is the first upward crossing of ``threshold``, the release the first downward crossing
    after it, both linearly interpolated between samples.

    Parameters
    ----------
    gripper : ndarray of shape (demo, time)
        Gripper command of each demonstration, 0 open .. 1 closed.
    times : ndarray of shape (time,)
        Time of each sample (s).
    threshold : float, default=GRIPPER_THRESHOLD
        Command level whose crossings mark the events.

    Returns
    -------
    grasp : ndarray of shape (demo,)
        Grasp time of each demonstration (s).
    release : ndarray of shape (demo,)
        Release time of each demonstration (s).
    """
    g = as_float_array(gripper, "gripper", ndim=2)
    t = as_float_array(times, "times", shape=(g.shape[1],))
    grasp, release = np.empty(len(g)), np.empty(len(g))
    for d, row in enumerate(g):
        above = row >= threshold
        up = np.flatnonzero(~above[:-1] & above[1:])
        if up.size == 0:
            raise CuebenchError(f"demonstration {d}: the gripper never closes (never rises through {threshold})")
        down = np.flatnonzero(above[:-1] & ~above[1:])
        down = down[down > up[0]]
        if down.size == 0:
            raise CuebenchError(f"demonstration {d}: the gripper never reopens after the grasp")
        grasp[d], release[d] = (_crossing(t, row, i, threshold) for i in (up[0], down[0]))
    return grasp, release


def _crossing(t, row, i, level):
    w = (level - row[i]) / (row[i + 1] - row[i])
    return float(t[i] + w * (t[i + 1] - t[i]))


def hand_at(hand, times, at):
    """Each demonstration's hand position at its own time ``at[d]``, linearly interpolated.

    Parameters
    ----------
    hand : ndarray of shape (demo, time, 3)
        Hand path of each demonstration.
    times : ndarray of shape (time,)
        Time of each sample (s).
    at : ndarray of shape (demo,)
        The time (s) at which to read each demonstration.

    Returns
    -------
    ndarray of shape (demo, 3)
    """
    hand = as_float_array(hand, "hand", ndim=3)
    at = as_float_array(at, "event times", shape=(hand.shape[0],))
    return np.stack([resample(times, h, [a])[0] for h, a in zip(hand, at)])


@dataclass
class Attachment:
    """An event's via-point: the object it is attached to, its mean time and the hand in that frame.

    Parameters
    ----------
    event : str
        ``"grasp"`` or ``"release"``.
    obj : str
        The object whose frame the via-point is expressed in.
    time : float
        Mean event time over demonstrations (s).
    offset : ndarray of shape (3,)
        Mean over demonstrations of the hand's position at the event in ``obj``'s frame (m).
    cov : ndarray of shape (3, 3)
        Covariance over demonstrations of that position (m^2).
    spread : dict of {str: float}
        For every candidate object, the trace of the hand's covariance at the event in its frame
        (m^2), the attachment rule's score.
    """

    event: str
    obj: str
    time: float
    offset: np.ndarray
    cov: np.ndarray
    spread: dict

    def target(self, poses: dict):
        """The via-point in the world for new poses.

        Parameters
        ----------
        poses : dict of {str: (ndarray of shape (3,), float)}
            Position (m) and yaw (rad) of each object, at least of ``obj``.

        Returns
        -------
        mean : ndarray of shape (3,)
            The offset mapped to the world by ``obj``'s new pose.
        cov : ndarray of shape (3, 3)
            The covariance rotated into the world.
        """
        frame = Frame.from_pose(*poses[self.obj])
        return frame.to_world(self.offset, self.cov)


def _event_local(ds, at, obj):
    pos = ds[f"position_{obj}"].values
    yaw = ds[f"yaw_{obj}"].values if f"yaw_{obj}" in ds else np.zeros(ds.sizes["demo"])
    hand = hand_at(ds["hand"].values, ds["time"].values, at)
    return np.stack([Frame.from_pose(p, y).to_local(h) for h, p, y in zip(hand, pos, yaw)])


def attach_events(ds: xr.Dataset, event_times: dict, fixed: dict | None = None) -> dict:
    """Attach each event to the object in whose frame the hand's position at the event varies least.

    The spread of an object is the trace of the covariance over demonstrations of the hand's position
    at the event in that object's frame; ties go to the object listed first.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set (at least 2 demonstrations) with ``hand``, ``position_<obj>`` and optionally
        ``yaw_<obj>`` (0 if absent).
    event_times : dict of {str: ndarray of shape (demo,)}
        Each event's time in every demonstration (s).
    fixed : dict of {str: str}, optional
        Attach these events to the given objects instead of choosing (the oracle).

    Returns
    -------
    dict of {str: Attachment}
        The attachment of every event of ``event_times``.
    """
    ds = validate_demo_set(ds, min_demos=2)
    objects = object_names(ds)
    fixed = dict(fixed or {})
    for event, obj in fixed.items():
        if event not in event_times:
            raise CuebenchError(f"attachment: unknown event {event!r}; events are {sorted(event_times)}")
        if obj not in objects:
            raise CuebenchError(f"attachment: event {event!r} fixed to {obj!r}, not an object of {objects}")
    out = {}
    for event, at in event_times.items():
        local = {o: _event_local(ds, at, o) for o in objects}
        covs = {o: np.cov(x.T) for o, x in local.items()}
        spread = {o: float(np.trace(c)) for o, c in covs.items()}
        obj = fixed.get(event) or min(objects, key=lambda o: (spread[o], objects.index(o)))
        out[event] = Attachment(event, obj, float(np.mean(at)), local[obj].mean(0), covs[obj], spread)
    return out


def check_poses(poses, objects) -> dict:
    """A situation's poses, checked for every object.

    Parameters
    ----------
    poses : dict of {str: (array_like of shape (3,), float)}
        Position (m) and yaw (rad) of each object; extra objects are ignored.
    objects : sequence of str
        The objects that must have a pose.

    Returns
    -------
    dict of {str: (ndarray of shape (3,), float)}
        The pose of each of ``objects``, as float arrays.
    """
    if not isinstance(poses, dict):
        raise CuebenchError(f"situation: expected a dict object -> (position, yaw), got {type(poses).__name__}")
    missing = [o for o in objects if o not in poses]
    if missing:
        raise CuebenchError(f"situation: missing pose of {missing}")
    out = {}
    for o in objects:
        try:
            pos, yaw = poses[o]
        except (TypeError, ValueError):
            raise CuebenchError(f"situation: pose of {o} must be (position (3,), yaw)") from None
        out[o] = (as_float_array(pos, f"position of {o}", shape=(3,)),
                  float(as_float_array(yaw, f"yaw of {o}", ndim=0)))
    return out


def promp_basis_weights(times, paths, n_basis: int, lmbda: float = 1e-10) -> np.ndarray:
    """ProMP weights of each path by ridge regression on the package's normalized RBFs.

    Parameters
    ----------
    times : ndarray of shape (time,)
        Time of each sample (s), from 0; the package normalizes it to [0, 1] in place, so it is
        given a copy.
    paths : ndarray of shape (demo, time, dims)
    n_basis : int
        Basis functions per dimension.
    lmbda : float, default=1e-10
        Ridge of the regression.

    Returns
    -------
    ndarray of shape (demo, dims * n_basis)
        Weights of each path, dimension-major as the package stores them.
    """
    paths = as_float_array(paths, "paths", ndim=3)
    p = ProMP(n_dims=paths.shape[2], n_weights_per_dim=n_basis)
    return np.stack([p.weights(np.array(times, float), y, lmbda=lmbda) for y in paths])


def promp_moments(promp: ProMP, times):
    """Mean and per-time covariance of a ProMP's paths on ``times``.

    Parameters
    ----------
    promp : movement_primitives.promp.ProMP
        A ProMP with a weight distribution.
    times : ndarray of shape (time,)
        Time of each sample (s), from 0 (given to the package as a copy).

    Returns
    -------
    mean : ndarray of shape (time, dims)
    cov : ndarray of shape (time, dims, dims)
        The blocks of the full path covariance at equal times, symmetrized.
    """
    n = len(times)
    mean = promp.mean_trajectory(np.array(times, float))
    full = promp.cov_trajectory(np.array(times, float)).reshape(promp.n_dims, n, promp.n_dims, n)
    cov = np.einsum("itjt->tij", full)
    return mean, 0.5 * (cov + np.swapaxes(cov, 1, 2))


class _Primitive:
    """What every primitive skill shares: checks, events, the gripper and the other channels."""

    name = "primitive"

    def __init__(self, n_basis: int = 20, channels=("gripper", "elevation")):
        self.n_basis = _check_positive(n_basis, "n_basis", integer=True, least=1)
        self.channels = tuple(channels)
        if "gripper" not in self.channels:
            raise CuebenchError("channels: the primitives need the 'gripper' channel (it marks grasp and release)")

    def _fit_common(self, ds):
        ds = validate_demo_set(ds, min_demos=2)
        for c in self.channels:
            if c not in ds or tuple(ds[c].dims) != ("demo", "time"):
                raise CuebenchError(f"demonstration set: missing channel variable '{c}' (demo, time)")
        if self.n_basis > ds.sizes["time"]:
            raise CuebenchError(f"n_basis: {self.n_basis} basis functions for {ds.sizes['time']} time steps")
        self.objects_ = object_names(ds)
        self.times_ = ds["time"].values.astype(float).copy()
        if self.times_[0] != 0.0:
            raise CuebenchError("demonstration set: the time axis must start at 0 (Table I's rescaled axis)")
        self.duration_ = float(self.times_[-1])
        self.n_demos_ = ds.sizes["demo"]
        grasp, release = gripper_events(ds["gripper"].values, self.times_)
        self.event_times_ = {"grasp": grasp, "release": release}
        self.channel_means_ = {}
        for c in self.channels:
            if c == "gripper":
                continue
            w = promp_basis_weights(self.times_, ds[c].values[:, :, None], self.n_basis)
            self.channel_means_[c] = ProMP(1, self.n_basis).trajectory_from_weights(
                self.times_.copy(), w.mean(0))[:, 0]
        return ds

    def _check_fitted(self):
        if not hasattr(self, "times_"):
            raise CuebenchError(f"{type(self).__name__}: not fitted yet; call fit() first")

    def _channels(self):
        t = self.times_
        closed = (t >= self.event_times_["grasp"].mean()) & (t < self.event_times_["release"].mean())
        out = {"gripper": closed.astype(float)}
        out.update({c: v.copy() for c, v in self.channel_means_.items()})
        return out

    def _result(self, mean, cov) -> Generalization:
        n = len(self.times_)
        return Generalization(self.times_.copy(), list(self.objects_), mean, cov,
                              np.zeros((0, n, 3)), np.zeros((0, n, 3, 3)), np.zeros((0, n, 3)),
                              np.zeros((0, n, 3, 3)), self._channels())

    def _poses(self, poses, priors):
        self._check_fitted()
        if priors != "none":
            raise CuebenchError(f"{self.name}: takes no cue priors (priors='none'), got {priors!r}")
        return check_poses(poses, self.objects_)


class ContextualProMP(_Primitive):
    """Contextual ProMP: a joint Gaussian over (object poses, ProMP weights), conditioned on new poses.

    The context of a demonstration is every object's (x, y, z, yaw) as recorded at its start; the
    joint covariance over demonstrations gets ``ridge`` I (m^2, rad^2) added, which makes it
    invertible and shrinks the context-to-weights regression towards the mean path.

    Parameters
    ----------
    n_basis : ProMP basis functions per dimension.
    ridge : positive ridge added to the joint covariance's diagonal.
    channels : per-(demo, time) variables; ``gripper`` is required.
    """

    name = "promp"

    def __init__(self, n_basis: int = 20, ridge: float = 1e-6, channels=("gripper", "elevation")):
        super().__init__(n_basis, channels)
        self.ridge = _check_positive(ridge, "ridge")

    def _context(self, poses_by_object) -> np.ndarray:
        return np.concatenate([np.r_[poses_by_object[o][0], poses_by_object[o][1]] for o in self.objects_])

    def fit(self, ds: xr.Dataset) -> "ContextualProMP":
        """Learn the joint Gaussian and the channels from a demonstration set.

        Parameters
        ----------
        ds : xarray.Dataset
            Demonstration set (at least 2 demonstrations) with ``hand``, the object poses and the
            ``channels``; its time axis starts at 0.

        Returns
        -------
        self : ContextualProMP
        """
        ds = self._fit_common(ds)
        yaw = {o: ds[f"yaw_{o}"].values if f"yaw_{o}" in ds else np.zeros(self.n_demos_) for o in self.objects_}
        ctx = np.stack([self._context({o: (ds[f"position_{o}"].values[d], yaw[o][d]) for o in self.objects_})
                        for d in range(self.n_demos_)])
        w = promp_basis_weights(self.times_, ds["hand"].values, self.n_basis)
        z = np.hstack([ctx, w])
        self.n_context_ = ctx.shape[1]
        self.joint_mean_ = z.mean(0)
        self.joint_cov_ = np.cov(z.T) + self.ridge * np.eye(z.shape[1])
        return self

    def weight_distribution(self, poses: dict):
        """The ProMP weights' Gaussian conditioned on new poses.

        Parameters
        ----------
        poses : dict of {str: (array_like of shape (3,), float)}
            Position (m) and yaw (rad) of each object.

        Returns
        -------
        mean : ndarray of shape (3 * n_basis,)
        cov : ndarray of shape (3 * n_basis, 3 * n_basis)
            Symmetrized.
        """
        ctx = self._context(check_poses(poses, self.objects_))
        cond = MVN(self.joint_mean_, self.joint_cov_).condition(np.arange(self.n_context_), ctx)
        return cond.mean, 0.5 * (cond.covariance + cond.covariance.T)

    def generalize(self, poses: dict, priors: str = "none", **_cues) -> Generalization:
        """Hand path and its covariance from the conditioned weight distribution, and the channels.

        Parameters
        ----------
        poses : dict of {str: (array_like of shape (3,), float)}
            Position (m) and yaw (rad) of each object.
        priors : {"none"}, default="none"
            The primitives take no cue priors; any other value is refused.
        **_cues
            Ignored (the cue arguments the paper's skill takes).

        Returns
        -------
        Generalization
            ``mean`` of shape (time, 3), ``cov`` of shape (time, 3, 3) and ``channels``; no frames.
        """
        poses = self._poses(poses, priors)
        m, c = self.weight_distribution(poses)
        promp = ProMP(3, self.n_basis).from_weight_distribution(m, c)
        return self._result(*promp_moments(promp, self.times_))


def condition_via_points(promp: ProMP, times, means, covs, duration: float) -> ProMP:
    """Condition a ProMP on via-points one after another.

    The package's ``via_points`` indexes a full covariance per via-point as ``cov[[i]]`` (shape
    (1, dims, dims)), which fails to broadcast for more than one dimension; chaining
    ``condition_position`` is the same posterior (conditioning on independent observations in turn).

    Parameters
    ----------
    promp : movement_primitives.promp.ProMP
        The prior, with a weight distribution.
    times : ndarray of shape (via,)
        Via-point times (s), in [0, duration].
    means : ndarray of shape (via, dims)
        Observed positions.
    covs : ndarray of shape (via, dims, dims)
        Observation covariances.
    duration : float
        Duration of the paths (s); the package's time is ``t / duration``.

    Returns
    -------
    movement_primitives.promp.ProMP
        The posterior.
    """
    times = as_float_array(times, "via-point times", ndim=1)
    means = as_float_array(means, "via-point means", shape=(len(times), promp.n_dims))
    covs = as_float_array(covs, "via-point covariances", shape=(len(times), promp.n_dims, promp.n_dims))
    if np.any(times < 0) or np.any(times > duration):
        raise CuebenchError(f"via-point times must lie in [0, {duration}] s, got {times.tolist()}")
    for t, m, c in zip(times, means, covs):
        promp = promp.condition_position(m, c, t=float(t), t_max=float(duration))
    return promp


class ViaPointProMP(_Primitive):
    """ProMP conditioned on learned via-points at the grasp and the release.

    Each event's time is its mean over demonstrations, its object the one whose frame holds the
    hand's position at the event most constant (:func:`attach_events`), its offset the mean hand
    position in that frame and its observation covariance the demonstrations' spread there
    (mapped to the world, plus :data:`VIA_FLOOR`). The weight covariance gets ``ridge`` I so that
    the path can bend towards via-points outside the few demonstrations' span. With a ridge as large
    as the chosen default (1 m^2) that prior says little away from the via-points: the conditioned
    path covariance is small only near them (standard deviations of the order of a metre between
    them), which the geometric IK ignores (it follows the mean) but the Jacobian IK would not.

    Parameters
    ----------
    n_basis, ridge, channels : as :class:`ContextualProMP`.
    attachment : dict event -> object, optional
        Fix the attachment (``ORACLE_ATTACHMENT`` is the oracle upper bound) instead of learning it.
    """

    name = "promp-via"

    def __init__(self, n_basis: int = 7, ridge: float = 1.0, channels=("gripper", "elevation"),
                 attachment: dict | None = None):
        super().__init__(n_basis, channels)
        self.ridge = _check_positive(ridge, "ridge")
        if attachment is not None and (not isinstance(attachment, dict) or set(attachment) - set(EVENTS)):
            raise CuebenchError(f"attachment: expected a dict with events among {EVENTS}, got {attachment!r}")
        self.attachment = None if attachment is None else dict(attachment)
        if self.attachment:
            self.name = "promp-oracle" if self.attachment == ORACLE_ATTACHMENT else "promp-fixed"

    def fit(self, ds: xr.Dataset) -> "ViaPointProMP":
        """Learn the weight distribution, the via-points and the channels from a demonstration set.

        Parameters
        ----------
        ds : xarray.Dataset
            Demonstration set (at least 2 demonstrations) with ``hand``, the object poses and the
            ``channels``; its time axis starts at 0.

        Returns
        -------
        self : ViaPointProMP
        """
        ds = self._fit_common(ds)
        w = promp_basis_weights(self.times_, ds["hand"].values, self.n_basis)
        self.weight_mean_ = w.mean(0)
        self.weight_cov_ = np.cov(w.T) + self.ridge * np.eye(w.shape[1])
        self.attachments_ = attach_events(ds, self.event_times_, fixed=self.attachment)
        return self

    def via_points(self, poses: dict):
        """The grasp and release via-points in the world for new poses.

        Parameters
        ----------
        poses : dict of {str: (array_like of shape (3,), float)}
            Position (m) and yaw (rad) of each object.

        Returns
        -------
        times : ndarray of shape (2,)
            Mean grasp and release times (s).
        means : ndarray of shape (2, 3)
            The attachments' offsets mapped by their objects' new poses (m).
        covs : ndarray of shape (2, 3, 3)
            The demonstrated spread rotated into the world, plus ``VIA_FLOOR`` I (m^2).
        """
        poses = check_poses(poses, self.objects_)
        targets = [self.attachments_[e].target(poses) for e in EVENTS]
        times = np.array([self.attachments_[e].time for e in EVENTS])
        means = np.stack([m for m, _ in targets])
        covs = np.stack([c + VIA_FLOOR * np.eye(3) for _, c in targets])
        return times, means, covs

    def generalize(self, poses: dict, priors: str = "none", **_cues) -> Generalization:
        """Hand path and its covariance from the ProMP conditioned on the via-points, and the channels.

        Parameters
        ----------
        poses : dict of {str: (array_like of shape (3,), float)}
            Position (m) and yaw (rad) of each object.
        priors : {"none"}, default="none"
            The primitives take no cue priors; any other value is refused.
        **_cues
            Ignored (the cue arguments the paper's skill takes).

        Returns
        -------
        Generalization
            ``mean`` of shape (time, 3), ``cov`` of shape (time, 3, 3) and ``channels``; no frames.
        """
        poses = self._poses(poses, priors)
        prior = ProMP(3, self.n_basis).from_weight_distribution(self.weight_mean_.copy(), self.weight_cov_.copy())
        promp = condition_via_points(prior, *self.via_points(poses), duration=self.duration_)
        return self._result(*promp_moments(promp, self.times_))


class SegmentDMP(_Primitive):
    """DMP segments start -> grasp -> release -> end with learned goals.

    Each demonstration's segment is resampled onto the mean segment duration and imitated by one
    DMP (``movement_primitives.dmp.DMP``, robot frame); the forcing-term weights, linear in the
    demonstration, are averaged over demonstrations. For new poses the segments start at the
    demonstrations' mean start point, then each starts where the previous one ended; the grasp and
    release goals are the learned attachments' targets (:func:`attach_events`), the last goal the
    demonstrations' mean end point. The path covariance is fixed, ``DMP_STD**2`` I.

    Parameters
    ----------
    n_basis : forcing-term weights per dimension.
    smooth_scaling : bool
        Pastor et al. (ICRA 2009)'s transformation system, whose spring towards a moved goal is
        phased in: without it the averaged forcing term no longer cancels the spring during a
        segment's demonstrated hold (the pause after the release), and the hand is pulled sideways
        towards the next goal at once.
    channels : as :class:`ContextualProMP`.
    """

    name = "dmp"

    def __init__(self, n_basis: int = 4, smooth_scaling: bool = True, channels=("gripper", "elevation")):
        super().__init__(n_basis, channels)
        if not isinstance(smooth_scaling, (bool, np.bool_)):
            raise CuebenchError(f"smooth_scaling: expected True or False, got {smooth_scaling!r}")
        self.smooth_scaling = bool(smooth_scaling)

    def fit(self, ds: xr.Dataset) -> "SegmentDMP":
        """Learn the segments' forcing terms, the goals' attachments and the channels.

        Parameters
        ----------
        ds : xarray.Dataset
            Demonstration set (at least 2 demonstrations) with ``hand``, the object poses and the
            ``channels``; its time axis starts at 0.

        Returns
        -------
        self : SegmentDMP
        """
        ds = self._fit_common(ds)
        self.attachments_ = attach_events(ds, self.event_times_)
        hand = ds["hand"].values
        bounds = [np.zeros(self.n_demos_), self.event_times_["grasp"], self.event_times_["release"],
                  np.full(self.n_demos_, self.duration_)]
        self.dt_ = float(self.times_[1] - self.times_[0])
        self.segments_ = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            span = float(np.mean(b - a))
            steps = max(3, int(round(span / self.dt_)) + 1)
            t_seg = np.linspace(0.0, span, steps)
            weights = []
            for h, ta, tb in zip(hand, a, b):
                path = resample(self.times_, h, ta + t_seg * (tb - ta) / span)
                dmp = self._dmp(span)
                dmp.imitate(t_seg, path)
                weights.append(dmp.forcing_term.weights_.copy())
            self.segments_.append((float(np.mean(a)), span, np.mean(weights, axis=0)))
        self.start_ = hand[:, 0].mean(0)
        self.end_ = hand[:, -1].mean(0)
        return self

    def _dmp(self, span):
        return DMP(n_dims=3, execution_time=span, dt=self.dt_, n_weights_per_dim=self.n_basis,
                   smooth_scaling=self.smooth_scaling)

    def goals(self, poses: dict) -> np.ndarray:
        """The segments' goals for new poses.

        Parameters
        ----------
        poses : dict of {str: (array_like of shape (3,), float)}
            Position (m) and yaw (rad) of each object.

        Returns
        -------
        ndarray of shape (3, 3)
            Grasp, release and end points in the robot frame (m), one per row.
        """
        poses = check_poses(poses, self.objects_)
        return np.stack([self.attachments_["grasp"].target(poses)[0], self.attachments_["release"].target(poses)[0],
                         self.end_])

    def generalize(self, poses: dict, priors: str = "none", **_cues) -> Generalization:
        """Hand path of the chained segments with the fixed covariance, and the channels.

        Parameters
        ----------
        poses : dict of {str: (array_like of shape (3,), float)}
            Position (m) and yaw (rad) of each object.
        priors : {"none"}, default="none"
            The primitives take no cue priors; any other value is refused.
        **_cues
            Ignored (the cue arguments the paper's skill takes).

        Returns
        -------
        Generalization
            ``mean`` of shape (time, 3), ``cov`` ``DMP_STD**2`` I of shape (time, 3, 3) and
            ``channels``; no frames.
        """
        poses = self._poses(poses, priors)
        start, pieces = self.start_, []
        for (t0, span, weights), goal in zip(self.segments_, self.goals(poses)):
            dmp = self._dmp(span)
            dmp.forcing_term.weights_[:, :] = weights
            dmp.configure(start_y=start, goal_y=goal)
            t, y = dmp.open_loop()
            pieces.append((t0 + t, y))
            start = y[-1]
        t_all = np.concatenate([t for t, _ in pieces])
        y_all = np.concatenate([y for _, y in pieces])
        keep = np.r_[True, np.diff(t_all) > 1e-9]   # a segment's first sample repeats the previous one's last
        mean = resample(t_all[keep], y_all[keep], np.clip(self.times_, t_all[0], t_all[keep][-1]))
        cov = np.broadcast_to(DMP_STD ** 2 * np.eye(3), (len(self.times_), 3, 3)).copy()
        return self._result(mean, cov)


#: The primitive skills by condition name, each a constructor taking the hyperparameters.
SKILLS = {
    "promp": ContextualProMP,
    "promp-via": ViaPointProMP,
    "promp-oracle": lambda **kw: ViaPointProMP(attachment=ORACLE_ATTACHMENT, **kw),
    "dmp": SegmentDMP,
}


def make_skill(name: str, **hyper):
    """A primitive skill by condition name, not yet fitted.

    Parameters
    ----------
    name : {"promp", "promp-via", "promp-oracle", "dmp"}
        A key of :data:`SKILLS`.
    **hyper
        Hyperparameters passed to the skill's constructor (e.g. ``n_basis``, ``ridge``).

    Returns
    -------
    ContextualProMP, ViaPointProMP or SegmentDMP
    """
    if name not in SKILLS:
        raise CuebenchError(f"unknown primitive skill {name!r}; known: {', '.join(SKILLS)}")
    return SKILLS[name](**hyper)

"""A skill learned in the frames of the objects (Section II-B, Figs. 2 and 5).

For each object ``n`` the hand path relative to that object, ``(t, x^(n))``, is
encoded by a GMM (K by BIC) and generalized by GMR (Table I) into
``xhat^(n)_t, Sigmahat^(n)_t``; optional social priors rescale those
covariances (Eq. 3, or a Bayesian replacement); for a new situation each
frame's Gaussians are mapped to the world and fused by their product.
Robot-side channels that are not positions (gripper command, elbow elevation)
are encoded by one more GMM over ``(t, channels)``.

The model can be updated one demonstration at a time (:mod:`cuebench.models.mixtures.incremental`)
without keeping the demonstrations: cue traces are kept as running means.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..common.data import cue_names, cue_variable, object_names, validate_demo_set
from ..common.errors import CuebenchError
from .frames import Frame, fuse_frames
from ..cues.fusion import apply_alpha, check_alpha, cue_traces, joint_of_means
from .gmm import GMM
from .incremental import update_direct, update_generative

PRIORS = ("none", "alpha", "scale")
#: Incremental methods: direct EM; generative with K kept; generative with K re-chosen by BIC.
UPDATE_METHODS = ("direct", "generative", "generative-bic")


@dataclass
class Generalization:
    """The generalized skill for one situation, on the model's time axis.

    Parameters
    ----------
    times : ndarray of shape (time,)
    objects : list of str
        Object frames, in the order of the ``object`` axis.
    mean : ndarray of shape (time, 3)
        The fused hand path (product of the frames' Gaussians).
    cov : ndarray of shape (time, 3, 3)
    frame_mean : ndarray of shape (object, time, 3)
        Each frame's GMR output mapped to the world.
    frame_cov : ndarray of shape (object, time, 3, 3)
    local_mean : ndarray of shape (object, time, 3)
        Each frame's GMR output in its object frame (after any cue prior).
    local_cov : ndarray of shape (object, time, 3, 3)
    channels : dict of {str: ndarray of shape (time,)}
        GMR mean of each robot-side channel (e.g. ``gripper``).
    """

    times: np.ndarray
    objects: list
    mean: np.ndarray
    cov: np.ndarray
    frame_mean: np.ndarray
    frame_cov: np.ndarray
    local_mean: np.ndarray
    local_cov: np.ndarray
    channels: dict


def frame_data(ds: xr.Dataset, obj: str) -> np.ndarray:
    """Hand path of every demonstration in ``obj``'s frame.

    Parameters
    ----------
    ds : xarray.Dataset
        Demonstration set with ``hand``, ``position_<obj>`` and optionally ``yaw_<obj>`` (0 if absent).
    obj : str
        Object name.

    Returns
    -------
    local : ndarray of shape (demo, time, 3)
    """
    hand = ds["hand"].values
    pos = ds[f"position_{obj}"].values
    yaw = ds[f"yaw_{obj}"].values if f"yaw_{obj}" in ds else np.zeros(ds.sizes["demo"])
    return np.stack([Frame.from_pose(p, y).to_local(h) for h, p, y in zip(hand, pos, yaw)])


class SkillModel:
    """GMM/GMR skill in object frames, with cue priors on the covariances.

    Parameters
    ----------
    k_range : iterable of int, default=range(2, 11)
        Candidate component numbers for BIC.
    covariance : {"paper", "total"}, default="paper"
        GMR covariance mode (Table I's, or the law of total covariance).
    channels : sequence of str, default=("gripper",)
        Names of per-(demo, time) variables encoded beside time.
    reg_covar : float, default=1e-6
    random_state : int, default=0
        Passed to EM.
    gmm_fit : callable ``(gmm, X) -> gmm``, optional
        How each GMM is fitted; default ``gmm.fit(X)``. The teaching loop passes a memoized fit
        (:func:`cuebench.sim.loop.run_cache.memo_fit`), which gives identical parameters.
    bic_points : float, optional
        Effective number of independent points per demonstration for the BIC: each GMM's
        ``n_effective`` is ``bic_points`` x the number of demonstrations (:class:`cuebench.models.mixtures.gmm.GMM`).
        Default None: the paper's BIC over all points.

    Attributes
    ----------
    objects_ : list of str
    times_ : ndarray of shape (time,)
    frame_gmms_ : dict of {str: GMM}
        Per object, the GMM over ``(t, x, y, z)`` in its frame.
    channel_gmm_ : GMM or None
        The GMM over ``(t, channels...)``.
    n_demos_ : int
        Demonstrations the model summarises.
    """

    def __init__(self, k_range=range(2, 11), covariance: str = "paper", channels=("gripper",),
                 reg_covar: float = 1e-6, random_state: int = 0, gmm_fit=None, bic_points: float | None = None):
        if bic_points is not None and (isinstance(bic_points, bool) or not isinstance(
                bic_points, (int, float, np.integer, np.floating)) or not (np.isfinite(bic_points) and bic_points >= 1)):
            raise CuebenchError(f"bic_points: an effective number of points per demonstration >= 1, got {bic_points!r}")
        self.bic_points = None if bic_points is None else float(bic_points)
        self.k_range = k_range
        self.covariance = covariance
        self.channels = tuple(channels)
        self.reg_covar = reg_covar
        self.random_state = random_state
        self.gmm_fit = gmm_fit

    def _gmm(self, n_demos: int | None = None) -> GMM:
        n_eff = None if self.bic_points is None or n_demos is None else max(2.0, self.bic_points * n_demos)
        return GMM(self.k_range, reg_covar=self.reg_covar, random_state=self.random_state, n_effective=n_eff)

    def _check_set(self, ds, min_demos=1):
        ds = validate_demo_set(ds, min_demos=min_demos)
        for c in self.channels:
            if c not in ds:
                raise CuebenchError(f"demonstration set: missing channel variable '{c}'")
        return ds

    def _data(self, ds):
        t = ds["time"].values
        n_d, n_t = ds.sizes["demo"], ds.sizes["time"]
        tt = np.tile(t, n_d)[:, None]
        frames = {o: np.hstack([tt, frame_data(ds, o).reshape(-1, 3)]) for o in self.objects_}
        chan = np.hstack([tt] + [ds[c].values.reshape(n_d * n_t, 1) for c in self.channels]) if self.channels else None
        return frames, chan

    def fit(self, ds: xr.Dataset, min_demos: int = 2) -> "SkillModel":
        """Encode a demonstration set.

        Parameters
        ----------
        ds : xarray.Dataset
            Demonstration set (:mod:`cuebench.models.common.data`) with the model's channels.
        min_demos : int, default=2
            Fewest demonstrations accepted (1 for the start of incremental teaching).

        Returns
        -------
        self : SkillModel
        """
        ds = self._check_set(ds, min_demos=max(1, int(min_demos)))
        self.objects_ = object_names(ds)
        self.times_ = ds["time"].values.copy()
        frames, chan = self._data(ds)
        fit = self.gmm_fit or (lambda gmm, X: gmm.fit(X))
        n_d = ds.sizes["demo"]
        self.frame_gmms_ = {o: fit(self._gmm(n_d), X) for o, X in frames.items()}
        self.channel_gmm_ = fit(self._gmm(n_d), chan) if chan is not None else None
        self._cue_sums, self.n_seen_ = None, 0
        self._accumulate_cues(ds)
        self.n_demos_ = self.n_seen_ = ds.sizes["demo"]
        return self

    def _accumulate_cues(self, ds):
        """Keep running sums of the cue traces (so Eq. 3 needs no stored demonstrations)."""
        names, old = cue_names(ds), self._cue_sums
        per_object = any("object" in ds[cue_variable(n)].dims for n in names)
        # demonstrations without a cue (or with other cues than the earlier ones) leave its mean undefined
        if not per_object or (old is None and self.n_seen_ > 0) or (old is not None and set(old[0]) != set(names)):
            self._cue_sums = None
            return
        traces, _ = cue_traces(ds, self.objects_)
        sums = {k: v.sum(0) + (old[0][k] if old else 0.0) for k, v in traces.items()}
        self._cue_sums = (sums, (old[1] if old else 0) + ds.sizes["demo"])

    def joint_cue(self) -> np.ndarray:
        """Eq. 3's joint spotlight, mean over the demonstrations seen.

        Returns
        -------
        joint : ndarray of shape (time, object)

        Raises
        ------
        CuebenchError
            Some demonstration carried no cue traces.
        """
        if self._cue_sums is None:
            raise CuebenchError("cue priors asked for, but the demonstrations carry no cue traces "
                                "(p_<cue>, e.g. p_gaze, p_speech); annotate them first (cuebench.sim.teacher.cues.annotate)")
        sums, n = self._cue_sums
        return joint_of_means({k: v / n for k, v in sums.items()})

    def update(self, ds_new: xr.Dataset, method: str = "generative-bic", rng: np.random.Generator | None = None):
        """Add demonstrations one at a time without the old ones.

        Parameters
        ----------
        ds_new : xarray.Dataset
            New demonstrations, same objects and time axis as the model's.
        method : {"direct", "generative", "generative-bic"}, default="generative-bic"
            See :data:`UPDATE_METHODS` and :mod:`cuebench.models.mixtures.incremental`.
        rng : numpy.random.Generator, optional
            For the generative methods' pseudo-demonstrations (default: seeded by ``random_state``
            plus the number of demonstrations seen).

        Returns
        -------
        self : SkillModel
        """
        self._check_fitted()
        ds_new = self._check_set(ds_new)
        if object_names(ds_new) != self.objects_:
            raise CuebenchError(f"update: objects {object_names(ds_new)} differ from the model's {self.objects_}")
        if not np.allclose(ds_new["time"].values, self.times_):
            raise CuebenchError("update: the new demonstration's time axis differs from the model's")
        if method not in UPDATE_METHODS:
            raise CuebenchError(f"update: method must be one of {UPDATE_METHODS}, got {method!r}")
        rng = rng or np.random.default_rng(self.random_state + self.n_demos_)
        for d in range(ds_new.sizes["demo"]):
            one = ds_new.isel(demo=[d])
            frames, chan = self._data(one)

            def upd(g, X):
                if method == "direct":
                    return update_direct(g, X)
                return update_generative(g, X, rng, reselect_k=method == "generative-bic", fit=self.gmm_fit)
            self.frame_gmms_ = {o: upd(self.frame_gmms_[o], X) for o, X in frames.items()}
            if chan is not None:
                self.channel_gmm_ = upd(self.channel_gmm_, chan)
            self._accumulate_cues(one)
            self.n_demos_ += 1
            self.n_seen_ = self.n_demos_
        return self

    def _check_fitted(self):
        if not hasattr(self, "frame_gmms_"):
            raise CuebenchError("SkillModel: not fitted yet; call fit() first")

    def local(self, times=None):
        """Each frame's GMR in its own coordinates (no cue prior).

        Parameters
        ----------
        times : array-like of shape (n_times,), optional
            Query times (default: the model's time axis, memoized).

        Returns
        -------
        mean : ndarray of shape (object, n_times, 3)
        cov : ndarray of shape (object, n_times, 3, 3)
        """
        self._check_fitted()
        if times is None:
            mean_l, cov_l, _ = self._situation_free()
            return mean_l, cov_l
        return self._local(np.asarray(times, float))

    def _local(self, t):
        out = [self.frame_gmms_[o].regress(t, [0], [1, 2, 3], covariance=self.covariance) for o in self.objects_]
        return np.stack([m for m, _ in out]), np.stack([c for _, c in out])

    def _parameters_key(self) -> str:
        """Digest of everything the situation-free regressions depend on (GMM parameters, mode, time axis)."""
        h = hashlib.blake2b(digest_size=16)
        h.update(f"{self.covariance}|{'|'.join(self.objects_)}|{'|'.join(self.channels)}".encode())
        h.update(np.ascontiguousarray(self.times_, float).tobytes())
        for g in [self.frame_gmms_[o] for o in self.objects_] + [self.channel_gmm_]:
            for a in (() if g is None else (g.weights_, g.means_, g.covariances_)):
                h.update(np.ascontiguousarray(a, float).tobytes())
        return h.hexdigest()

    def _situation_free(self):
        """The regressions no situation changes (each frame's local GMR, the channels' GMR), as copies.

        Memoized by :meth:`_parameters_key`: an experiment generalizes one model to many situations,
        and these three regressions would otherwise be redone for every episode. A refit, an
        incremental update or another covariance mode changes the key, so the memo cannot go stale.
        """
        key = self._parameters_key()
        memo = getattr(self, "_memo", None)
        if memo is None or memo[0] != key:
            mean_l, cov_l = self._local(self.times_)
            channels = {}
            if self.channel_gmm_ is not None:
                cm, _ = self.channel_gmm_.regress(self.times_, [0], list(range(1, 1 + len(self.channels))))
                channels = {c: cm[:, i] for i, c in enumerate(self.channels)}
            memo = self._memo = (key, mean_l, cov_l, channels)
        _, mean_l, cov_l, channels = memo
        return mean_l.copy(), cov_l.copy(), {c: v.copy() for c, v in channels.items()}

    def generalize(self, poses: dict, priors: str = "none", alpha: float = 0.5,
                   cov_scale: np.ndarray | None = None) -> Generalization:
        """Generalize to a situation.

        Parameters
        ----------
        poses : dict of {str: (position, yaw)}
            Per object its position (3,) and yaw about z (rad).
        priors : {"none", "alpha", "scale"}, default="none"
            ``"alpha"``: Eq. 3 with the demonstrations' mean cues; ``"scale"``: multiply each frame's
            covariances by ``cov_scale`` (e.g. a Bayesian model's posterior covariance scale).
        alpha : float, default=0.5
            Eq. 3's weight, in [0, 1) (``priors="alpha"``).
        cov_scale : ndarray of shape (object, time), optional
            Positive factors (``priors="scale"``).

        Returns
        -------
        generalization : Generalization
        """
        self._check_fitted()
        if priors not in PRIORS:
            raise CuebenchError(f"priors: must be one of {PRIORS}, got {priors!r}")
        missing = [o for o in self.objects_ if o not in poses]
        if missing:
            raise CuebenchError(f"situation: missing pose of {missing}")
        mean_l, cov_l, channels = self._situation_free()
        if priors == "alpha":
            cov_l = apply_alpha(cov_l, self.joint_cue(), check_alpha(alpha))
        elif priors == "scale":
            if cov_scale is None:
                raise CuebenchError("priors='scale' needs cov_scale of shape (object, time)")
            s = np.asarray(cov_scale, float)
            if s.shape != cov_l.shape[:2] or not np.all(np.isfinite(s)) or np.any(s <= 0):
                raise CuebenchError(f"cov_scale: expected positive finite (object, time) = {cov_l.shape[:2]}, got {s.shape}")
            cov_l = cov_l * s[:, :, None, None]
        frames = [Frame.from_pose(*poses[o]) for o in self.objects_]
        w = [f.to_world(m, c) for f, m, c in zip(frames, mean_l, cov_l)]
        mean, cov = fuse_frames(frames, mean_l, cov_l)
        return Generalization(self.times_.copy(), list(self.objects_), mean, cov,
                              np.stack([m for m, _ in w]), np.stack([c for _, c in w]), mean_l, cov_l, channels)

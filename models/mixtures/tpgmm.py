"""Task-parameterized GMM with GMR (TP-GMM/GMR), a peer of the paper's per-frame GMMs.

After Calinon 2016, "A tutorial on task-parameterized movement learning and retrieval",
Intelligent Service Robotics 9(1), Sections 2-3: one GMM over the demonstrations expressed in
every task frame, each component's frames multiplied for a new situation, then GMR on time.
The frames, the two products, fitting in the data's span and the cue scale are described in
``docs/peer-methods.md`` (section "TP-GMM").
"""
from __future__ import annotations

import numpy as np
import xarray as xr

from ..common.data import object_names, validate_demo_set
from ..common.errors import CuebenchError
from .frames import Frame, product_of_gaussians
from .gmm import GMM
from .gmr import COVARIANCE_MODES, Conditioner
from .skill import Generalization, frame_data

#: Priors :meth:`TPGMMSkill.generalize` accepts: none, or a covariance scale per (object, time).
PRIORS = ("none", "scale")
#: How each component's frames are multiplied: ``"joint"``, the tutorial's Eq. 5 over (time, space)
#: (:func:`transformed_product`); ``"given-time"``, the spatial Gaussians given time, the time
#: marginal kept (:func:`product_given_time`).
PRODUCTS = ("joint", "given-time")
START = "start"


def extended_frame(frame: Frame) -> Frame:
    """A spatial frame extended by time: ``A = blockdiag(1, R)``, ``b = (0, p)`` (tutorial Eq. 1).

    Parameters
    ----------
    frame : Frame
        A spatial frame of dimension D, rotation ``R`` of shape (D, D) and origin ``p`` of shape (D,).

    Returns
    -------
    extended : Frame
        The frame of dimension D + 1 on ``(t, x)``: identity on time, ``frame`` on space.
    """
    D = frame.b.size
    A = np.eye(D + 1)
    A[1:, 1:] = frame.A
    return Frame(A, np.r_[0.0, frame.b])


def transformed_product(frames, means, covs):
    """Tutorial Eq. 5: map each frame's Gaussians by ``(A_j, b_j)`` and multiply them.

    Parameters
    ----------
    frames : sequence of J :class:`cuebench.models.mixtures.frames.Frame` of dimension D
    means : ndarray of shape (J, K, D), frame-local means
    covs : ndarray of shape (J, K, D, D), frame-local covariances

    Returns
    -------
    mean : ndarray of shape (K, D)
    cov : ndarray of shape (K, D, D)
    """
    frames = list(frames)
    means, covs = np.asarray(means, float), np.asarray(covs, float)
    if means.ndim != 3 or covs.shape != means.shape + (means.shape[-1],):
        raise CuebenchError(f"transformed_product: means (J, K, D) and covs (J, K, D, D), got {means.shape}, "
                            f"{covs.shape}")
    if len(frames) != means.shape[0]:
        raise CuebenchError(f"transformed_product: {len(frames)} frames but {means.shape[0]} Gaussian sets")
    w = [f.to_world(m, c) for f, m, c in zip(frames, means, covs)]
    return product_of_gaussians(np.stack([m for m, _ in w]), np.stack([c for _, c in w]))


def product_given_time(frames, means, covs):
    """Each component's product of its frames' spatial Gaussians *given time*, as a time-space Gaussian.

    Variant of :func:`transformed_product` for time-driven TP-GMR: in every frame ``j`` the component's
    spatial conditional ``x | t ~ N(mu_x + g_j (t - mu_t), S_j)`` is mapped to the world and the J
    conditionals are multiplied at each ``t`` (precision ``P = sum_j Lambda_j``, ``Lambda_j =
    (R_j S_j R_j^T)^-1``); the time marginal ``N(mu_t, s_tt)``, shared by the frames, is kept as it
    is. The joint product of :func:`transformed_product` also multiplies the time marginals and
    lets the frames' spatial disagreement move the component in time; this one does not.
    Returned as the Gaussian whose GMR on time gives that product: mean ``(mu_t, m)``, time-space
    covariance ``h s_tt``, spatial covariance ``P^-1 + h h^T s_tt`` with
    ``m = P^-1 sum_j Lambda_j (R_j mu_x,j + p_j)`` and gain ``h = P^-1 sum_j Lambda_j R_j g_j``.

    Parameters
    ----------
    frames : sequence of J Frame of dimension D
        Time-extended frames (:func:`extended_frame`): identity on time, a rotation and origin on space.
    means : ndarray of shape (J, K, D)
        Every component's frame-local mean, time first. The time entries are taken from frame 0
        (they are the same in every frame).
    covs : ndarray of shape (J, K, D, D)
        Every component's frame-local covariance, time first. The time variance ``s_tt`` is
        taken from frame 0 (the same in every frame).

    Returns
    -------
    mean : ndarray of shape (K, D)
        ``(mu_t, m)`` per component.
    cov : ndarray of shape (K, D, D)
        The time-space covariance whose conditional on time is the product's.
    """
    frames = list(frames)
    means, covs = np.asarray(means, float), np.asarray(covs, float)
    if means.ndim != 3 or covs.shape != means.shape + (means.shape[-1],):
        raise CuebenchError(f"product_given_time: means (J, K, D) and covs (J, K, D, D), got {means.shape}, "
                            f"{covs.shape}")
    if len(frames) != means.shape[0]:
        raise CuebenchError(f"product_given_time: {len(frames)} frames but {means.shape[0]} Gaussian sets")
    s_tt = covs[0, :, 0, 0]                                                   # (K,), the same in every frame
    gain = covs[:, :, 1:, 0] / covs[:, :, :1, 0]                              # (J, K, 3)
    cond = covs[:, :, 1:, 1:] - gain[..., :, None] * covs[:, :, None, 0, 1:]  # (J, K, 3, 3)
    R = np.stack([f.A[1:, 1:] for f in frames])[:, None]                      # (J, 1, 3, 3)
    p = np.stack([f.b[1:] for f in frames])[:, None]                          # (J, 1, 3)
    lam = np.linalg.inv(R @ cond @ np.swapaxes(R, -1, -2))                    # (J, K, 3, 3)
    cov_x = np.linalg.inv(lam.sum(axis=0))
    cov_x = 0.5 * (cov_x + np.swapaxes(cov_x, -1, -2))
    world_mean = np.einsum("jkab,jkb->jka", np.broadcast_to(R, lam.shape), means[:, :, 1:]) + p
    world_gain = np.einsum("jkab,jkb->jka", np.broadcast_to(R, lam.shape), gain)
    m = np.einsum("kab,kb->ka", cov_x, np.einsum("jkab,jkb->ka", lam, world_mean))
    h = np.einsum("kab,kb->ka", cov_x, np.einsum("jkab,jkb->ka", lam, world_gain))
    K, D = means.shape[1], means.shape[2]
    out_mean = np.concatenate([means[0, :, :1], m], axis=1)
    out_cov = np.zeros((K, D, D))
    out_cov[:, 0, 0] = s_tt
    out_cov[:, 1:, 0] = out_cov[:, 0, 1:] = h * s_tt[:, None]
    out_cov[:, 1:, 1:] = cov_x + h[:, :, None] * h[:, None, :] * s_tt[:, None, None]
    return out_mean, out_cov


def span_basis(X, rtol: float = 1e-9):
    """Orthonormal basis of the centred data's span, from its singular value decomposition.

    Parameters
    ----------
    X : array-like of shape (n_points, D)
    rtol : float, default=1e-9
        A direction is kept when its singular value exceeds ``rtol`` times the largest one.

    Returns
    -------
    basis : ndarray of shape (D, r), or None
        Orthonormal columns spanning ``X - X.mean(axis=0)``; None when the data span all D dimensions.
    """
    X = np.asarray(X, float)
    _, sv, vt = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)
    keep = sv > rtol * sv[0]
    if keep.all():
        return None
    return vt[keep].T


def fit_in_span(gmm: GMM, X, fit=None):
    """EM on ``X`` in its span (:func:`span_basis`), the components mapped back to ``X``'s coordinates.

    For a span basis ``V`` the covariances are ``V Sigma_r V^T + reg_covar (I - V V^T)``: the
    span's EM covariance, and ``gmm.reg_covar`` in the directions the data never vary (why, in
    ``docs/peer-methods.md``, section "TP-GMM"). When the data span all dimensions, EM runs on ``X``.

    Parameters
    ----------
    gmm : GMM
        The unfitted mixture (its K range, ``reg_covar``, seed and BIC settings).
    X : ndarray of shape (n_points, D)
    fit : callable, optional
        ``fit(gmm, Y) -> GMM`` fits ``gmm`` to ``Y`` and returns the fitted mixture (default
        ``gmm.fit(Y)``; e.g. a memoizing fit).

    Returns
    -------
    fitted : GMM
        The mixture as fitted, in span coordinates (r dimensions) unless the data span all D.
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    covariances : ndarray of shape (K, D, D)
        Symmetric, in ``X``'s coordinates.
    """
    fit = fit or (lambda g, data: g.fit(data))
    V = span_basis(X)
    if V is None:
        g = fit(gmm, X)
        return g, g.weights_, g.means_, g.covariances_
    centre = X.mean(axis=0)
    g = fit(gmm, (X - centre) @ V)
    means = centre + g.means_ @ V.T
    null = np.eye(X.shape[1]) - V @ V.T
    covs = V @ g.covariances_ @ V.T + gmm.reg_covar * null
    return g, g.weights_, means, 0.5 * (covs + np.swapaxes(covs, 1, 2))


def scale_spatial(cov, factor) -> np.ndarray:
    """Scale the spatial part of time-space covariances, keeping time's marginal and its regression.

    For ``Sigma = [[s_tt, s_tx], [s_xt, S_xx]]`` (time first) the spatial covariance given time,
    ``S_xx - s_xt s_tt^-1 s_tx``, is multiplied by ``factor``; ``s_tt`` and ``s_xt`` (hence the
    component's time extent and its mean path) are unchanged. This is the per-component
    counterpart of the paper's method, which scales each frame's GMR covariance given time.

    Parameters
    ----------
    cov : ndarray of shape (..., 1 + D, 1 + D)
        Time-space covariances, time first.
    factor : ndarray broadcastable to cov.shape[:-2]
        Positive, finite factors.

    Returns
    -------
    scaled : ndarray of shape (..., 1 + D, 1 + D)
        Symmetric.
    """
    cov = np.asarray(cov, float)
    f = np.asarray(factor, float)
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise CuebenchError("scale_spatial: factors must be positive and finite")
    s_tt = cov[..., :1, :1]
    s_xt = cov[..., 1:, :1]
    explained = s_xt @ np.swapaxes(s_xt, -1, -2) / s_tt
    out = cov.copy()
    out[..., 1:, 1:] = explained + f[..., None, None] * (cov[..., 1:, 1:] - explained)
    return 0.5 * (out + np.swapaxes(out, -1, -2))


class TPGMMSkill:
    """TP-GMM/GMR skill over the object frames (and optionally the start frame).

    Parameters
    ----------
    k_range : iterable of int, default=range(2, 11)
        Candidate component numbers for BIC (one GMM over the stacked frame-local data).
    covariance : {"paper", "total"}, default="paper"
        GMR covariance mode (``"paper"``: the paper's Table I).
    channels : sequence of str, default=("gripper",)
        Per-(demo, time) variables encoded beside time by a second GMM.
    start_frame : bool, default=False
        Add the fixed frame at the demonstrations' mean start of the hand.
    reg_covar, random_state, bic_points, gmm_fit :
        As :class:`cuebench.models.mixtures.skill.SkillModel`.
    product : {"joint", "given-time"}, default="joint"
        How each component's frames are multiplied (:data:`PRODUCTS`): the tutorial's Eq. 5
        (:func:`transformed_product`) or given time (:func:`product_given_time`).
    """

    def __init__(self, k_range=range(2, 11), covariance: str = "paper", channels=("gripper",),
                 start_frame: bool = False, reg_covar: float = 1e-6, random_state: int = 0,
                 bic_points: float | None = None, gmm_fit=None, product: str = "joint"):
        if product not in PRODUCTS:
            raise CuebenchError(f"product: must be one of {PRODUCTS}, got {product!r}")
        self.product = product
        if covariance not in COVARIANCE_MODES:
            raise CuebenchError(f"covariance: must be one of {COVARIANCE_MODES}, got {covariance!r}")
        if bic_points is not None and (isinstance(bic_points, bool) or not isinstance(
                bic_points, (int, float, np.integer, np.floating))
                or not (np.isfinite(bic_points) and bic_points >= 1)):
            raise CuebenchError(f"bic_points: an effective number of points per demonstration >= 1, got {bic_points!r}")
        self.k_range = k_range
        self.covariance = covariance
        self.channels = tuple(channels)
        self.start_frame = bool(start_frame)
        self.reg_covar = reg_covar
        self.random_state = random_state
        self.bic_points = None if bic_points is None else float(bic_points)
        self.gmm_fit = gmm_fit

    def _gmm(self, n_demos: int) -> GMM:
        n_eff = None if self.bic_points is None else max(2.0, self.bic_points * n_demos)
        return GMM(self.k_range, reg_covar=self.reg_covar, random_state=self.random_state, n_effective=n_eff)

    def _local_paths(self, ds) -> list:
        """Each frame's hand paths (demo, time, 3), in :attr:`frames_` order."""
        paths = [frame_data(ds, o) for o in self.objects_]
        if self.start_frame:
            paths.append(ds["hand"].values - self.start_)
        return paths

    def fit(self, ds: xr.Dataset) -> "TPGMMSkill":
        """Encode a demonstration set: one GMM over time and the hand in every frame, one over the channels.

        Parameters
        ----------
        ds : xarray.Dataset
            Demonstration set (:func:`cuebench.models.common.data.validate_demo_set`, at least 2
            demonstrations) with ``hand`` (demo, time, 3), each object's ``position_<obj>`` and
            optionally ``yaw_<obj>``, and every one of :attr:`channels` as a (demo, time) variable.

        Returns
        -------
        self : TPGMMSkill
            Fitted: ``frames_``, ``times_`` (time,), ``weights_`` (K,), ``means_`` (K, 1 + 3 P) and
            ``covariances_`` (K, 1 + 3 P, 1 + 3 P) over ``[t, x^(1), ..., x^(P)]``, ``channel_gmm_``.
        """
        ds = validate_demo_set(ds, min_demos=2)
        for c in self.channels:
            if c not in ds:
                raise CuebenchError(f"demonstration set: missing channel variable '{c}'")
            if tuple(ds[c].dims) != ("demo", "time"):
                raise CuebenchError(f"demonstration set: channel '{c}' has dims {ds[c].dims}, expected (demo, time)")
        self.objects_ = object_names(ds)
        self.frames_ = list(self.objects_) + ([START] if self.start_frame else [])
        self.times_ = ds["time"].values.astype(float).copy()
        self.start_ = ds["hand"].values[:, 0, :].mean(axis=0)
        n_d, n_t = ds.sizes["demo"], ds.sizes["time"]
        tt = np.tile(self.times_, n_d)[:, None]
        X = np.hstack([tt] + [p.reshape(-1, 3) for p in self._local_paths(ds)])
        fit = self.gmm_fit or (lambda gmm, data: gmm.fit(data))
        self.gmm_, self.weights_, self.means_, self.covariances_ = fit_in_span(self._gmm(n_d), X, fit)
        self.n_components_ = self.weights_.size
        self.channel_gmm_ = None
        if self.channels:
            chan = np.hstack([tt] + [ds[c].values.reshape(n_d * n_t, 1) for c in self.channels])
            self.channel_gmm_ = fit(self._gmm(n_d), chan)
        self.n_demos_ = n_d
        return self

    def _check_fitted(self):
        if not hasattr(self, "gmm_"):
            raise CuebenchError("TPGMMSkill: not fitted yet; call fit() first")

    def frame_components(self):
        """Every component restricted to each frame's columns (time and that frame's hand position).

        Returns
        -------
        means : ndarray of shape (frame, K, 4)
            Frame-local means ``(t, x, y, z)``, frames in :attr:`frames_` order.
        covariances : ndarray of shape (frame, K, 4, 4)
            Frame-local covariances, time first.
        """
        self._check_fitted()
        cols = [np.r_[0, 1 + 3 * j: 4 + 3 * j] for j in range(len(self.frames_))]
        mu, sig = self.means_, self.covariances_
        return (np.stack([mu[:, c] for c in cols]),
                np.stack([sig[:, c[:, None], c[None, :]] for c in cols]))

    def task_frames(self, poses: dict) -> list:
        """The time-extended frames ``(A_j, b_j)`` of a situation (:func:`extended_frame`).

        Parameters
        ----------
        poses : dict of {str: (position, yaw)}
            Per object its position (3,) and yaw about z (rad); every fitted object is needed.

        Returns
        -------
        frames : list of Frame
            Frames of dimension 4 in :attr:`frames_` order (the start frame, if fitted, last).
        """
        self._check_fitted()
        if not isinstance(poses, dict):
            raise CuebenchError(f"situation: expected a dict object -> (position, yaw), got {type(poses).__name__}")
        missing = [o for o in self.objects_ if o not in poses]
        if missing:
            raise CuebenchError(f"situation: missing pose of {missing}")
        frames = [Frame.from_pose(*poses[o]) for o in self.objects_]
        if self.start_frame:
            frames.append(Frame(np.eye(3), self.start_))
        return [extended_frame(f) for f in frames]

    def _scaled(self, cov_l, mean_l, priors, cov_scale):
        if priors not in PRIORS:
            raise CuebenchError(f"priors: TP-GMM takes one of {PRIORS}, got {priors!r}")
        if priors == "none":
            return cov_l
        if cov_scale is None:
            raise CuebenchError("priors='scale' needs cov_scale of shape (object, time)")
        s = np.asarray(cov_scale, float)
        want = (len(self.objects_), self.times_.size)
        if s.shape != want or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise CuebenchError(f"cov_scale: expected positive finite (object, time) = {want}, got {s.shape}")
        # each component's factor is read at its time centre (shared by the frames: one time column)
        centres = mean_l[0, :, 0]
        f = np.stack([np.interp(centres, self.times_, row) for row in s])           # (object, K)
        out = cov_l.copy()
        out[:len(self.objects_)] = scale_spatial(cov_l[:len(self.objects_)], f)
        return out

    def generalize(self, poses: dict, priors: str = "none", alpha: float = 0.5,
                   cov_scale: np.ndarray | None = None) -> Generalization:
        """Generalize to a situation (the interface of :meth:`cuebench.models.mixtures.skill.SkillModel.generalize`).

        Parameters
        ----------
        poses : dict of {str: (position, yaw)}
            Per object its position (3,) and yaw about z (rad).
        priors : {"none", "scale"}, default="none"
            ``"scale"``: multiply each object frame's component covariances (spatial part given
            time, :func:`scale_spatial`) by ``cov_scale`` read at the component's time centre.
            The start frame is never scaled.
        alpha : float, default=0.5
            Unused (Eq. 3 is the paper's method's); accepted for the common interface.
        cov_scale : ndarray of shape (object, time), optional
            Positive finite factors on the model's time axis (``priors="scale"``).

        Returns
        -------
        generalization : Generalization
            ``mean`` (time, 3) and ``cov`` (time, 3, 3) are the TP-GMR of the frames' product;
            ``frame_mean`` (object, time, 3) and ``frame_cov`` (object, time, 3, 3) each object
            frame's GMR of its own components mapped to the world, ``local_mean``/``local_cov``
            the same in the frame; ``channels`` the GMR of each channel (time,).
        """
        self._check_fitted()
        frames = self.task_frames(poses)
        mean_l, cov_l = self.frame_components()
        cov_l = self._scaled(cov_l, mean_l, priors, cov_scale)
        multiply = transformed_product if self.product == "joint" else product_given_time
        mean_p, cov_p = multiply(frames, mean_l, cov_l)
        t = self.times_
        mean, cov = Conditioner(self.weights_, mean_p, cov_p, [0], [1, 2, 3]).regress(t, self.covariance)
        per = [Conditioner(self.weights_, m, c, [0], [1, 2, 3]).regress(t, self.covariance)
               for m, c in zip(mean_l[:len(self.objects_)], cov_l[:len(self.objects_)])]
        local_mean, local_cov = np.stack([m for m, _ in per]), np.stack([c for _, c in per])
        world = [Frame(f.A[1:, 1:], f.b[1:]).to_world(m, c) for f, m, c in zip(frames, local_mean, local_cov)]
        return Generalization(t.copy(), list(self.objects_), mean, cov,
                              np.stack([m for m, _ in world]), np.stack([c for _, c in world]),
                              local_mean, local_cov, self._channel_paths())

    def component_spread(self) -> tuple[np.ndarray, np.ndarray]:
        """Each object frame's component spread given time and the components' time centres.

        The TP-GMM counterpart of the GMR envelope whose shape model (d) relates to the cues
        (:mod:`cuebench.models.bayesian.bayes_shape`).

        Returns
        -------
        log_sd : ndarray of shape (object, K)
            ``log sqrt(tr(S_x|t) / 3)`` of every component's spatial covariance given time in each
            object frame (the quantity :func:`scale_spatial` scales).
        centres : ndarray of shape (K,)
            The components' time means (s).
        """
        _, cov = self.frame_components()
        cov = cov[:len(self.objects_)]
        cond = cov[..., 1:, 1:] - cov[..., 1:, :1] @ cov[..., :1, 1:] / cov[..., :1, :1]
        log_sd = 0.5 * np.log(np.trace(cond, axis1=-2, axis2=-1) / 3.0)
        return log_sd, self.means_[:, 0].copy()

    def _channel_paths(self) -> dict:
        if self.channel_gmm_ is None:
            return {}
        cm, _ = self.channel_gmm_.regress(self.times_, [0], list(range(1, 1 + len(self.channels))))
        return {c: cm[:, i] for i, c in enumerate(self.channels)}

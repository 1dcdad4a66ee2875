"""Bayesian cue models: a hierarchical envelope model around Eq. 3 (Section III-C).

Eq. 3 shrinks each object frame's GMR covariance by ``1 - alpha pbar^G pbar^S`` with ``alpha``
chosen by hand; here the factor is learned: ``x_djt - mu_jt ~ N(0, s_djt^2 Sigma_jt)`` with
``log s_djt = a_j + b c_djt + f_j(t)`` (model (a)), or the paper's rule with ``alpha`` estimated
(``link="alpha"``), sampled by NUTS (PyMC, nutpie) on whitened residuals. Model (b) is in
:mod:`cuebench.models.bayesian.bayes_niw`, the comparison in :mod:`cuebench.models.bayesian.bayes_compare`.
"""
from __future__ import annotations

import json
import time as _time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr
from scipy.special import logsumexp

from ..common.checks import as_float_array, check_probability, check_spd
from ..common import compat
from ..common.compute import sampler_cores
from ..common.errors import CuebenchError
from ..common.io import write_json, write_netcdf
from ..kernels.smooth_bases import hsgp_basis, rw_basis

LINKS = ("log-linear", "alpha")
SMOOTHS = ("hsgp", "rw", None)
MIN_DEMOS = 2
RHAT_MAX = 1.01
ESS_MIN = 400
LOG_2PI = float(np.log(2 * np.pi))


# ---------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class EnvelopeData:
    """One session's checked inputs and their whitened residuals (built by :func:`prepare`).

    Parameters
    ----------
    x : ndarray of shape (demo, frame, time, D)
        Hand position in each object's frame.
    mean : ndarray of shape (frame, time, D)
        GMR mean of each frame.
    cov : ndarray of shape (frame, time, D, D)
        GMR covariance of each frame (SPD).
    cue : ndarray of shape (demo, frame, time)
        Joint cue ``p^G_dj p^S_d`` in [0, 1].
    tau : ndarray of shape (time,)
        Time rescaled to [0, 1].
    z : ndarray of shape (demo, frame, time, D)
        Whitened residuals ``L^-1 (x - mean)``.
    log_jac : ndarray of shape (frame, time)
        ``-sum log diag L`` (density Jacobian).
    """

    x: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    cue: np.ndarray
    tau: np.ndarray
    z: np.ndarray
    log_jac: np.ndarray

    @property
    def shape(self):
        """(demo, frame, time, D)."""
        return self.x.shape

    @property
    def cue_mean(self) -> np.ndarray:
        """Demonstration-averaged cue (frame, time): what reproduction uses."""
        return self.cue.mean(axis=0)

    def subset(self, demos) -> "EnvelopeData":
        """The same session restricted to some demonstrations (GMR unchanged).

        Parameters
        ----------
        demos : sequence of int

        Returns
        -------
        data : EnvelopeData
        """
        demos = np.asarray(demos, int)
        return EnvelopeData(self.x[demos], self.mean, self.cov, self.cue[demos], self.tau,
                            self.z[demos], self.log_jac)


def prepare(x, mean, cov, cue, time=None, min_demos: int = MIN_DEMOS) -> EnvelopeData:
    """Check the envelope inputs and whiten the residuals once.

    Parameters
    ----------
    x : ndarray of shape (demo, frame, time, D)
        Hand positions relative to each object frame.
    mean : ndarray of shape (frame, time, D)
        GMR mean per frame and time step.
    cov : ndarray of shape (frame, time, D, D)
        GMR covariance per frame and time step, symmetric positive definite.
    cue : ndarray of shape (demo, frame, time)
        Joint cue per demonstration, the product of its cues (``p_gaze[..., obj] * p_speech``,
        :func:`cuebench.models.cues.fusion.cue_product`), in [0, 1].
    time : ndarray of shape (time,), optional
        Strictly increasing time stamps; default ``0..T-1``.
    min_demos : int
        Fewest demonstrations accepted (the cue coefficient needs several).

    Raises
    ------
    CuebenchError
        NaN or inf, wrong shapes, mismatched lengths, cues outside [0, 1],
        non-SPD covariances, too few demonstrations or time steps.
    """
    x = as_float_array(x, "x", ndim=4)
    n_demo, n_frame, n_t, dim = x.shape
    if n_demo < min_demos:
        raise CuebenchError(f"x: too few demonstrations ({n_demo}, need at least {min_demos})")
    if n_frame < 1 or dim < 1:
        raise CuebenchError(f"x: empty frame or space axis in shape {x.shape}")
    if n_t < 3:
        raise CuebenchError(f"x: too few time steps ({n_t}, need at least 3)")
    mean = as_float_array(mean, "mean", ndim=3)
    if mean.shape != (n_frame, n_t, dim):
        raise CuebenchError(f"mean: expected (frame, time, D) = {(n_frame, n_t, dim)} to match x {x.shape}, "
                            f"got {mean.shape}")
    cov = as_float_array(cov, "cov", ndim=4)
    if cov.shape != (n_frame, n_t, dim, dim):
        raise CuebenchError(f"cov: expected (frame, time, D, D) = {(n_frame, n_t, dim, dim)}, got {cov.shape}")
    cov = check_spd(cov, "cov")
    cue = as_float_array(cue, "cue", ndim=3)
    if cue.shape != (n_demo, n_frame, n_t):
        raise CuebenchError(f"cue: expected (demo, frame, time) = {(n_demo, n_frame, n_t)}, got {cue.shape} "
                            "(one joint cue per demonstration, frame and time step)")
    cue = check_probability(cue, "cue")
    if time is None:
        time = np.arange(n_t, dtype=float)
    time = as_float_array(time, "time", ndim=1)
    if time.size != n_t:
        raise CuebenchError(f"time: {time.size} time stamps for {n_t} time steps")
    if np.any(np.diff(time) <= 0):
        raise CuebenchError("time: time stamps must be strictly increasing")
    tau = (time - time[0]) / (time[-1] - time[0])
    chol = np.linalg.cholesky(cov)                                            # (J, T, D, D)
    resid = x - mean[None]                                                   # (N, J, T, D)
    # One batched triangular solve over every residual, done once outside the PyMC graph: the GMR
    # covariance is data, so the sampler never refactors it.
    z = np.linalg.solve(np.broadcast_to(chol, resid.shape + (dim,)), resid[..., None])[..., 0]
    log_jac = -np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)
    return EnvelopeData(x, mean, cov, cue, tau, z, log_jac)


def envelope_logpdf(data: EnvelopeData, scale2) -> np.ndarray:
    """Log density of every demonstration point under ``N(mean, scale2 * cov)``.

    Parameters
    ----------
    data : EnvelopeData
    scale2 : array broadcastable to (..., demo, frame, time)
        Variance factor ``s^2`` (leading axes, e.g. posterior draws, are kept).

    Returns
    -------
    ndarray (..., demo, frame, time)
        ``log N(x_djt; mu_jt, s^2 Sigma_jt)`` in frame coordinates, computed from
        the whitened residuals plus the Jacobian.
    """
    s2 = np.asarray(scale2, float)
    q = np.einsum("njtd,njtd->njt", data.z, data.z)
    dim = data.z.shape[-1]
    return (-0.5 * dim * (LOG_2PI + np.log(s2)) - 0.5 * q / s2 + data.log_jac)


# ---------------------------------------------------------------------------
# priors and model specification
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class CuePrior:
    """Normal prior on the cue coefficient ``b`` (log sd per unit of joint cue).

    ``CuePrior()`` is the generic prior N(0, 1); :func:`calibrate` returns the
    predictive for a new session learned across sessions. Plain data: JSON.

    Parameters
    ----------
    b_mu : float, default=0.0
    b_sd : float, default=1.0
        > 0.
    source : str, default="generic"
        Where the prior comes from.
    n_sessions : int, default=0
        Sessions it was calibrated on.
    extra : dict
        JSON-ready details (posterior summaries, diagnostics).
    """

    b_mu: float = 0.0
    b_sd: float = 1.0
    source: str = "generic"
    n_sessions: int = 0
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if not (np.isfinite(self.b_mu) and np.isfinite(self.b_sd) and self.b_sd > 0):
            raise CuebenchError(f"CuePrior: need finite b_mu and b_sd > 0, got {self.b_mu}, {self.b_sd}")

    def to_dict(self) -> dict:
        """The prior as a JSON-ready dict (with ``kind="cuebench.CuePrior"``).

        Returns
        -------
        d : dict
        """
        return {"kind": "cuebench.CuePrior", **asdict(self)}

    def save(self, path) -> Path:
        """Write the prior as JSON, atomically.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        path : Path
        """
        return write_json(self.to_dict(), path)

    @classmethod
    def from_dict(cls, d: dict) -> "CuePrior":
        """A prior from :meth:`to_dict`'s data.

        Parameters
        ----------
        d : dict

        Returns
        -------
        prior : CuePrior

        Raises
        ------
        CuebenchError
            Not a cue prior, or a bad field.
        """
        if d.get("kind") != "cuebench.CuePrior":
            raise CuebenchError("not a cuebench cue prior (kind != 'cuebench.CuePrior')")
        try:
            return cls(float(d["b_mu"]), float(d["b_sd"]), str(d.get("source", "")),
                       int(d.get("n_sessions", 0)), dict(d.get("extra", {})))
        except (KeyError, TypeError, ValueError) as exc:
            raise CuebenchError(f"cue prior: bad field ({exc})") from None

    @classmethod
    def load(cls, path) -> "CuePrior":
        """Read a prior written by :meth:`save`.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        prior : CuePrior
        """
        path = Path(path)
        if not path.is_file():
            raise CuebenchError(f"{path}: no such file")
        try:
            d = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise CuebenchError(f"{path}: unreadable cue prior ({exc})") from None
        return cls.from_dict(d)


@dataclass(frozen=True)
class EnvelopeSpec:
    """Which envelope model to build.

    Parameters
    ----------
    link : {"log-linear", "alpha"}, default="log-linear"
        Model (a)'s ``b c`` or Eq. 3's ``0.5 log1p(-alpha c)`` on ``log s``.
    intercept : bool, default=True
        Per-frame ``a_j``.
    smooth : {"hsgp", "rw", None}, default="rw"
        Smooth term over time: Hilbert-space GP, random walk on knots, or none.
    alpha : float, optional
        Fixed alpha for ``link="alpha"`` (None: ``alpha ~ Beta(2, 2)``).
    n_basis : int, default=20
        Random-walk knots or HSGP basis functions.
    centered : bool, default=False
        HSGP weights drawn directly with their prior sd (True) or as standard normals times it
        (False, non-centred).
    eta : float, optional
        Fixed HSGP amplitude (None: ``eta ~ HalfNormal(1)``).
    ell : float or None, default=0.2
        Fixed HSGP length scale on time in [0, 1] (None: ``ell ~ LogNormal(log 0.25, 0.35)``).
    """

    link: str = "log-linear"
    intercept: bool = True
    smooth: str | None = "rw"
    alpha: float | None = None
    n_basis: int = 20
    centered: bool = False
    eta: float | None = None
    ell: float | None = 0.2

    def __post_init__(self):
        if self.link not in LINKS:
            raise CuebenchError(f"link: must be one of {LINKS}, got {self.link!r}")
        if self.smooth not in SMOOTHS:
            raise CuebenchError(f"smooth: must be one of {SMOOTHS}, got {self.smooth!r}")
        if self.alpha is not None and not (0.0 <= self.alpha < 1.0):
            raise CuebenchError(f"alpha: must lie in [0, 1), got {self.alpha}")
        if int(self.n_basis) < 2:
            raise CuebenchError(f"n_basis: need at least 2, got {self.n_basis}")


MODEL_A = EnvelopeSpec()
ALPHA_ESTIMATED = EnvelopeSpec(link="alpha", intercept=False, smooth=None)


# ---------------------------------------------------------------------------
# model building
# ---------------------------------------------------------------------------
def build_model(sessions, spec: EnvelopeSpec = MODEL_A, prior: CuePrior | None = None):
    """The PyMC envelope model for one session or, hierarchically, several.

    Parameters
    ----------
    sessions : EnvelopeData or list of EnvelopeData
        One session: ``b`` gets ``prior``. Several: ``b_s`` are partially pooled
        (model (c)); ``prior`` is then unused.
    spec : EnvelopeSpec
    prior : CuePrior, optional (default generic N(0, 1))

    Returns
    -------
    pymc.Model with one observed block of whitened residuals per session,
    ``z`` (demo, frame, time, dim) or ``z_<s>`` for several sessions.
    """
    import pymc as pm

    if isinstance(sessions, EnvelopeData):
        sessions = [sessions]
    sessions = list(sessions)
    if not sessions:
        raise CuebenchError("sessions: need at least one session")
    prior = prior or CuePrior()
    n_sess = len(sessions)
    J = sessions[0].z.shape[1]
    if any(s.z.shape[1] != J for s in sessions):
        raise CuebenchError("sessions: every session needs the same object frames")
    coords = {"frame": np.arange(J), "session": np.arange(n_sess), "basis": np.arange(int(spec.n_basis))}
    with pm.Model(coords=coords) as model:
        # Random variables are created in a fixed order (cue terms, smooth term, likelihoods):
        # the order sets the sampler's parameter vector, so it keeps seeded draws repeatable.
        cue_terms = _cue_terms(spec, prior, n_sess)
        smooth_terms = _smooth_terms(spec, sessions[0].tau, n_sess)
        for s, d in enumerate(sessions):
            pick = (lambda v: v[s]) if n_sess > 1 else (lambda v: v)
            _session_likelihood(spec, d, s, n_sess, cue_terms, smooth_terms, pick)
    return model


def _cue_terms(spec: EnvelopeSpec, prior: CuePrior, n_sess: int) -> dict:
    """Intercepts ``a`` and the cue coefficient ``b`` (or ``alpha`` of Eq. 3's nested link)."""
    import pymc as pm
    import pytensor.tensor as pt

    out = {}
    if spec.intercept:
        out["a"] = pm.Normal("a", 0.0, 1.0, dims=("session", "frame") if n_sess > 1 else "frame")
    if spec.link == "log-linear":
        if n_sess == 1:
            # Prior as data: generic and calibrated fits share one compiled model.
            b_prior = pm.Data("b_prior", np.array([prior.b_mu, prior.b_sd], float))
            # Fixed start: the initial point must not depend on the swapped-in prior.
            out["b"] = pm.Normal("b", b_prior[0], b_prior[1], initval=0.0)
        else:
            mu_b = pm.Normal("mu_b", 0.0, 1.0)
            tau_b = pm.Gamma("tau_b", alpha=2.0, beta=10.0)   # boundary-avoiding: few sessions
            # Non-centred: three expert sessions' b_s lie close together, and the posterior of tau_b
            # reaches 0.015, below the sd with which a session's data pin its b_s down (~0.05): there
            # the centred form has the funnel (its divergences sat at tau_b ~ 0.015, against a mean
            # of 0.12) and this form has none at target_accept 0.95.
            b_raw = pm.Normal("b_raw", 0.0, 1.0, dims="session")
            out["b"] = pm.Deterministic("b_session", mu_b + tau_b * b_raw, dims="session")
    else:
        out["alpha"] = (pm.Beta("alpha", 2.0, 2.0) if spec.alpha is None
                        else pt.as_tensor_variable(float(spec.alpha)))
    return out


def _smooth_terms(spec: EnvelopeSpec, tau, n_sess: int) -> dict:
    """The smooth term's weights: HSGP basis weights or random-walk steps."""
    import pymc as pm
    import pytensor.tensor as pt

    dims_w = ("session", "frame", "basis") if n_sess > 1 else ("frame", "basis")
    if spec.smooth == "hsgp":
        eta = pm.HalfNormal("eta", 1.0) if spec.eta is None else pt.as_tensor_variable(float(spec.eta))
        ell = (pm.LogNormal("ell", np.log(0.25), 0.35) if spec.ell is None
               else pt.as_tensor_variable(float(spec.ell)))
        omega0 = hsgp_basis(tau, int(spec.n_basis))[1]
        # ExpQuad spectral density, square-rooted (the prior sd of each basis weight).
        sqrt_psd = eta * pt.sqrt(np.sqrt(2 * np.pi) * ell) * pt.exp(-0.25 * ell ** 2 * omega0 ** 2)
        if spec.centered:   # data inform every weight strongly: centred mixes better
            return {"w_all": pm.Normal("beta", 0.0, sqrt_psd, dims=dims_w)}
        return {"w_all": pm.Normal("beta_raw", 0.0, 1.0, dims=dims_w) * sqrt_psd}
    if spec.smooth == "rw":
        sigma_rw = pm.HalfNormal("sigma_rw", 0.3)
        return {"sigma_rw": sigma_rw, "steps": pm.Normal("steps", 0.0, 1.0, dims=dims_w)}
    return {}


def _session_likelihood(spec: EnvelopeSpec, d, s: int, n_sess: int, cue_terms: dict, smooth_terms: dict, pick):
    """Session ``s``'s whitened residuals ``z ~ N(0, s^2)`` with ``log s = a + b cue + f(t)``."""
    import pymc as pm
    import pytensor.tensor as pt

    if n_sess == 1:
        # Residuals and cues as data (no static shape): a compiled sampler is reused
        # for every session with the same spec and time grid (see _sample).
        cue_d = pm.Data("cue_obs", d.cue)
        z_d = pm.Data("z_obs", d.z)
    else:
        cue_d, z_d = pt.as_tensor_variable(d.cue), d.z
    log_s = pt.zeros_like(cue_d)                                    # (demo, frame, time)
    if spec.intercept:
        log_s = log_s + pick(cue_terms["a"])[None, :, None]
    if spec.link == "log-linear":
        log_s = log_s + pick(cue_terms["b"]) * cue_d
    else:
        log_s = log_s + 0.5 * pt.log1p(-cue_terms["alpha"] * cue_d)
    if spec.smooth == "hsgp":
        phi = hsgp_basis(d.tau, int(spec.n_basis))[0]
        log_s = log_s + pt.dot(pick(smooth_terms["w_all"]), phi.T)[None]      # (frame, time)
    elif spec.smooth == "rw":
        phi = rw_basis(d.tau, int(spec.n_basis))
        walk = pt.cumsum(pick(smooth_terms["steps"]) * smooth_terms["sigma_rw"], axis=1)
        walk = walk - walk.mean(axis=1, keepdims=True)
        log_s = log_s + pt.dot(walk, phi.T)[None]
    pm.Normal("z" if n_sess == 1 else f"z_{s}", 0.0, pt.exp(log_s)[..., None], observed=z_d)


# ---------------------------------------------------------------------------
# fitting
# ---------------------------------------------------------------------------
@dataclass
class EnvelopeFit:
    """A fitted envelope model: posterior draws plus what reproduction needs.

    Parameters
    ----------
    idata : arviz.InferenceData
    spec : EnvelopeSpec
    data : EnvelopeData
        The session it was fitted to.
    prior : CuePrior
    seconds : float, default=0.0
        Wall time of the fit.
    """

    idata: object
    spec: EnvelopeSpec
    data: EnvelopeData
    prior: CuePrior
    seconds: float = 0.0

    def draws(self, name: str) -> np.ndarray:
        """Posterior draws of a variable, chains stacked.

        Parameters
        ----------
        name : str

        Returns
        -------
        draws : ndarray of shape (n_draws, ...)
        """
        da = self.idata.posterior[name]
        return da.values.reshape((-1,) + da.shape[2:])

    def log_scale_draws(self, cue=None, part: str = "all") -> np.ndarray:
        """Posterior draws of ``log s`` at a cue.

        ``part="cue"`` keeps only the cue term (``b c`` or ``0.5 log1p(-alpha c)``),
        i.e. the cue's effect on top of the GMR envelope; ``"all"`` adds the
        intercept and smooth term (the learned recalibration of the GMR covariance).

        Parameters
        ----------
        cue : array-like of shape (frame, time), optional
            Default: the demonstrations' average, as reproduction uses.
        part : {"all", "cue"}, default="all"

        Returns
        -------
        log_s : ndarray of shape (n_draws, frame, time)
        """
        J, T = self.data.cov.shape[:2]
        cue = self.data.cue_mean if cue is None else check_probability(
            as_float_array(cue, "cue", shape=(J, T)), "cue")
        if part == "all":
            return _log_scale(self.idata.posterior, self.spec, self.data.tau, cue)
        if part == "cue":
            spec = EnvelopeSpec(link=self.spec.link, intercept=False, smooth=None, alpha=self.spec.alpha)
            return _log_scale(self.idata.posterior, spec, self.data.tau, cue)
        raise CuebenchError(f"part: 'all' or 'cue', got {part!r}")

    def covariance_scale(self, cue=None, statistic: str = "mean", part: str = "all") -> np.ndarray:
        """Factor ``s^2`` multiplying the GMR covariances (replaces Eq. 3's).

        Parameters
        ----------
        cue : array-like of shape (frame, time), optional
        statistic : {"mean", "median"}, default="mean"
            Posterior mean or median of ``s^2``.
        part : {"all", "cue"}, default="all"
            See :meth:`log_scale_draws`.

        Returns
        -------
        scale : ndarray of shape (frame, time)
        """
        s2 = np.exp(2 * self.log_scale_draws(cue, part))
        if statistic == "mean":
            return s2.mean(0)
        if statistic == "median":
            return np.median(s2, 0)
        raise CuebenchError(f"statistic: 'mean' or 'median', got {statistic!r}")

    def diagnostics(self) -> dict:
        """Convergence summary of the fit (:func:`diagnostics`).

        Returns
        -------
        diagnostics : dict
        """
        return diagnostics(self.idata)

    def save(self, path) -> Path:
        """Write the InferenceData as NetCDF, atomically.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        path : Path
        """
        return write_netcdf(self.idata, path)


def _log_scale(posterior, spec: EnvelopeSpec, tau, cue, session: int | None = None) -> np.ndarray:
    """log s (S, frame, time) from posterior draws at cue (frame, time).

    ``session`` picks one session of a hierarchical (model (c)) posterior.
    """
    def get(name):
        da = posterior[name]
        v = da.values.reshape((-1,) + da.shape[2:])
        return v if session is None else v[:, session]

    n_draw = posterior.sizes["chain"] * posterior.sizes["draw"]
    out = np.zeros((n_draw,) + cue.shape)
    if spec.intercept:
        out += get("a")[:, :, None]
    if spec.link == "log-linear":
        b = get("b") if "b" in posterior else get("b_session")
        out += b[:, None, None] * cue[None]
    else:
        alpha = posterior["alpha"].values.reshape(-1) if spec.alpha is None else np.full(n_draw, spec.alpha)
        out += 0.5 * np.log1p(-alpha[:, None, None] * cue[None])
    if spec.smooth == "hsgp":
        phi, omega = hsgp_basis(tau, int(spec.n_basis))
        eta, ell = (posterior[k].values.reshape(-1) if getattr(spec, k) is None else np.full(n_draw, getattr(spec, k))
                    for k in ("eta", "ell"))
        sqrt_psd = eta[:, None] * np.sqrt(np.sqrt(2 * np.pi) * ell[:, None]) * np.exp(
            -0.25 * ell[:, None] ** 2 * omega[None] ** 2)
        w = get("beta") if spec.centered else get("beta_raw") * sqrt_psd[:, None, :]
        out += np.einsum("tm,sjm->sjt", phi, w)
    elif spec.smooth == "rw":
        phi = rw_basis(tau, int(spec.n_basis))
        sig = posterior["sigma_rw"].values.reshape(-1)
        walk = np.cumsum(get("steps") * sig[:, None, None], axis=2)
        walk -= walk.mean(axis=2, keepdims=True)
        out += np.einsum("tk,sjk->sjt", phi, walk)
    return out


def default_sampler() -> str:
    """The sampler used when none is named: "nutpie" when importable, else "pymc".

    ``tests/bench/bench_bayes.py`` compares the two on one session.

    Returns
    -------
    sampler : {"nutpie", "pymc"}
    """
    try:
        import nutpie  # noqa: F401
    except ImportError:
        return "pymc"
    return "nutpie"


#: nutpie models compiled in this process, by structure (spec, frames, time grid); numba
#: compilation takes longer than sampling one session, and leave-one-out refits only
#: change the data.
_COMPILED: dict = {}


def _structure_key(spec: EnvelopeSpec, data: EnvelopeData):
    return (json.dumps(asdict(spec), sort_keys=True), data.z.shape[1:], data.tau.tobytes())


def _nutpie_cached(model, key, draws, tune, chains, cores, seed, target_accept, low_rank):
    """nutpie on a compiled model reused across sessions of one structure (``key``).

    Same draws as ``pm.sample(nuts_sampler="nutpie")`` with the same seed; the
    data (``pm.Data`` containers) are swapped into the cached compiled model.
    """
    import nutpie

    updates = {v.name: v.get_value() for v in model.data_vars}
    compiled = _COMPILED.get(key)
    if compiled is None:
        compiled = nutpie.compile_pymc_model(model)
        if len(_COMPILED) >= 8:
            _COMPILED.pop(next(iter(_COMPILED)))
        _COMPILED[key] = compiled
    else:
        compiled = compiled.with_data(**updates)
    idata = nutpie.sample(compiled, draws=draws, tune=tune, chains=chains, cores=cores, target_accept=target_accept,
                          seed=int(seed), progress_bar=False,
                          **compat.nutpie_mass_matrix(low_rank))
    return _with_observed(idata, model)


def _with_observed(idata, model):
    """``idata`` with the model's observed data, as ``pm.sample`` would attach them (public API only)."""
    observed = {rv.name: np.asarray(model.rvs_to_values[rv].eval()) for rv in model.observed_RVs}
    coords = {k: np.asarray(v) for k, v in model.coords.items() if v is not None}
    dims = {k: list(v) for k, v in model.named_vars_to_dims.items() if k in observed}
    compat.add_group(idata, "observed_data", compat.dict_to_dataset(observed, coords=coords, dims=dims, sample_dims=()))
    return idata


def _nutpie_kernel(model, kernel, draws, tune, chains, cores, seed, target_accept, low_rank):
    """nutpie on the model's log density written out (:mod:`cuebench.models.kernels.envelope_kernel`): no compile."""
    import nutpie

    from ..kernels.envelope_kernel import nutpie_model

    idata = nutpie.sample(nutpie_model(*kernel), draws=draws, tune=tune, chains=chains, cores=cores,
                          target_accept=target_accept, seed=int(seed), progress_bar=False,
                          **compat.nutpie_mass_matrix(low_rank))
    return _with_observed(idata, model)


def _sample(model, draws, tune, chains, cores, seed, target_accept, sampler, low_rank=True, key=None, kernel=None):
    """NUTS on ``model``. nutpie samples ``kernel`` = ``(sessions, spec, prior)`` through the compiled log
    density of :mod:`cuebench.models.kernels.envelope_kernel` when it covers them, else the PyMC model (compiled
    once per ``key``)."""
    cores = sampler_cores(chains, cores)
    import pymc as pm

    if sampler == "auto":
        sampler = default_sampler()
    if sampler not in ("pymc", "nutpie"):
        raise CuebenchError(f"sampler: 'auto', 'pymc' or 'nutpie', got {sampler!r}")
    if sampler == "nutpie" and kernel is not None:
        from ..kernels.envelope_kernel import supports

        if supports(kernel[1], kernel[0]):
            return _nutpie_kernel(model, kernel, draws, tune, chains, cores, seed, target_accept, low_rank)
    if sampler == "nutpie" and key is not None:
        return _nutpie_cached(model, key, draws, tune, chains, cores, seed, target_accept, low_rank)
    with model:
        if sampler == "nutpie":
            # Low-rank mass matrix: b and the smooth term are correlated through the cue's
            # time course, which a diagonal mass matrix mixes slowly.
            return pm.sample(draws=draws, tune=tune, chains=chains, cores=cores, random_seed=seed,
                             target_accept=target_accept, nuts_sampler="nutpie", progressbar=False,
                             nuts_sampler_kwargs=compat.nutpie_mass_matrix(low_rank))
        return pm.sample(draws=draws, tune=tune, chains=chains, cores=cores, random_seed=seed, nuts_sampler="pymc",
                         target_accept=target_accept, progressbar=False, compute_convergence_checks=False)


def fit_envelope(data: EnvelopeData, spec: EnvelopeSpec = MODEL_A, prior: CuePrior | None = None,
                 draws: int = 1000, tune: int = 1000, chains: int = 2, cores: int | None = None, seed: int = 0,
                 target_accept: float = 0.95, predictive: int = 100, sampler: str = "auto") -> EnvelopeFit:
    """Fit the envelope model to one session by NUTS.

    Parameters
    ----------
    data : EnvelopeData
        From :func:`prepare`.
    spec : EnvelopeSpec
        ``MODEL_A`` (default), ``ALPHA_ESTIMATED`` or any variant.
    prior : CuePrior, optional
        Prior on ``b`` (generic N(0, 1) by default; calibrated from :func:`calibrate`).
    draws, tune, chains, cores, seed, target_accept :
        NUTS settings; ``seed`` fixes every random number. ``cores`` (chains run at once) defaults to
        :func:`cuebench.models.common.compute.sampler_cores` (one per core); the draws do not depend on it.
    predictive : int
        Prior and posterior predictive draws stored in the InferenceData (0: none).
    sampler : "auto" (nutpie if installed), "pymc" or "nutpie".

    Returns
    -------
    EnvelopeFit
        ``idata`` holds posterior, sample_stats, observed_data, prior and
        posterior predictive groups and a ``log_likelihood`` by whole
        demonstration (``z`` with dims chain, draw, demo).
    """
    if not isinstance(data, EnvelopeData):
        raise CuebenchError("data: expected EnvelopeData from cuebench.models.bayesian.bayes.prepare(...)")
    prior = prior or CuePrior()
    t0 = _time.perf_counter()
    model = build_model(data, spec, prior)
    idata = _sample(model, draws, tune, chains, cores, seed, target_accept, sampler,
                    key=_structure_key(spec, data), kernel=([data], spec, prior))
    _attach(idata, model, data, spec, predictive, seed)
    idata.posterior.attrs.update({"cuebench_spec": json.dumps(asdict(spec)),
                                  "cuebench_prior": json.dumps(prior.to_dict())})
    return EnvelopeFit(idata, spec, data, prior, _time.perf_counter() - t0)


def _attach(idata, model, data: EnvelopeData, spec, predictive: int, seed: int):
    """Predictive checks and the by-demonstration log-likelihood group."""
    import pymc as pm

    if predictive:
        with model:
            prior_pred = pm.sample_prior_predictive(draws=predictive, random_seed=seed + 1)
            post = compat.group(idata, "posterior")
            n_keep = max(1, predictive // post.sizes["chain"])
            step = max(1, post.sizes["draw"] // n_keep)
            thin = post.sel(draw=slice(None, None, step))
            trace = compat.with_constant_data(thin, {v.name: v.get_value() for v in model.data_vars})
            post_pred = pm.sample_posterior_predictive(trace, random_seed=seed + 2, progressbar=False)
        compat.extend(idata, prior_pred)
        compat.add_group(idata, "posterior_predictive", compat.group(post_pred, "posterior_predictive"))
    # Whole-demonstration log-likelihood, so az.loo over demonstrations is possible.
    lp = demo_log_lik(idata.posterior, spec, data)
    C, S = idata.posterior.sizes["chain"], idata.posterior.sizes["draw"]
    compat.add_group(idata, "log_likelihood", xr.Dataset(
        {"z": (("chain", "draw", "demo"), lp.reshape(C, S, -1))},
        coords={"chain": idata.posterior["chain"].values, "draw": idata.posterior["draw"].values,
                "demo": np.arange(lp.shape[-1])}))


def demo_log_lik(posterior, spec: EnvelopeSpec, data: EnvelopeData) -> np.ndarray:
    """Per-draw log-likelihood of each demonstration with its own cues.

    Sums ``log N(x_djt; mu_jt, s_djt^2 Sigma_jt)`` over frames, time and space.

    Parameters
    ----------
    posterior : xarray.Dataset
        Posterior group of a fit.
    spec : EnvelopeSpec
    data : EnvelopeData

    Returns
    -------
    loglik : ndarray of shape (n_draws, demo)
    """
    out = []
    for d in range(data.shape[0]):
        ls = _log_scale(posterior, spec, data.tau, data.cue[d])                 # (S, J, T)
        lp = envelope_logpdf(data.subset([d]), np.exp(2 * ls)[:, None])         # (S, 1, J, T)
        out.append(lp.sum(axis=(1, 2, 3)))
    return np.stack(out, axis=1)


def predictive_log_density(fit: EnvelopeFit, test: EnvelopeData, cue=None) -> np.ndarray:
    """Held-out log predictive density of each test demonstration.

    ``log mean_s exp(sum_{j,t} log N(x_djt; mu_jt, s_s(j,t)^2 Sigma_jt))``: the whole
    demonstration is the unit (time steps are not exchangeable).

    Parameters
    ----------
    fit : EnvelopeFit
    test : EnvelopeData
        Held-out demonstrations on the same GMR envelope.
    cue : array-like of shape (frame, time), optional
        Where the scale is taken; default the training demonstrations' average cue (the
        envelope reproduction would use).

    Returns
    -------
    lpd : ndarray of shape (demo,)
        In nats.
    """
    return log_mean_exp(predictive_log_density_draws(fit, test, cue))["lpd"]


def predictive_log_density_draws(fit: EnvelopeFit, test: EnvelopeData, cue=None) -> np.ndarray:
    """Per posterior draw, the log density of each whole test demonstration.

    Parameters
    ----------
    fit : EnvelopeFit
    test : EnvelopeData
    cue : array-like of shape (frame, time), optional

    Returns
    -------
    lp : ndarray of shape (n_draws, demo)
    """
    ls = fit.log_scale_draws(cue)                                               # (S, J, T)
    return envelope_logpdf(test, np.exp(2 * ls)[:, None]).sum(axis=(2, 3))     # (S, demo)


#: Pareto k-hat above which a Monte Carlo mean of densities rests on a few draws and its error
#: estimate is not to be trusted (Vehtari et al. 2024, "Pareto smoothed importance sampling").
PARETO_K_MAX = 0.7


def log_mean_exp(lp) -> dict:
    """``log mean_s exp(lp[s, d])`` per column ``d`` of a (draw, demo) array, with its Monte Carlo error.

    * ``lpd``: ``logsumexp(lp, axis=0) - log S``;
    * ``mcse``: the delta-method standard error of that log of a mean, ``sd(w) / (sqrt(S) mean(w))``
      with ``w = exp(lp - max lp)``, the draws taken as independent (correlated MCMC draws make
      the true error larger);
    * ``pareto_k``: the shape of a generalized Pareto fit to the largest ``w``
      (:func:`arviz.psislw`); above :data:`PARETO_K_MAX` the mean is carried by a few draws
      and ``mcse`` understates the error (NaN with fewer than 20 draws).

    Whole-demonstration log densities differ by tens of nats between draws, so these means are
    often carried by a few draws: compare models by them only with this error in view.

    Parameters
    ----------
    lp : array-like of shape (n_draws, demo)
        Finite log densities.

    Returns
    -------
    dict
        ``{"lpd", "mcse", "pareto_k"}``, each an ndarray of shape (demo,).
    """
    lp = np.asarray(lp, float)
    if lp.ndim != 2 or lp.shape[0] < 1 or not np.all(np.isfinite(lp)):
        raise CuebenchError(f"log densities: expected a finite (draw, demo) array, got shape {lp.shape}")
    S = lp.shape[0]
    w = np.exp(lp - lp.max(axis=0))
    mcse = w.std(axis=0, ddof=1) / (np.sqrt(S) * w.mean(axis=0)) if S > 1 else np.full(lp.shape[1], np.inf)
    k = np.full(lp.shape[1], np.nan)
    if S >= 20:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # arviz warns for every k above 0.7: reported instead
            k = np.atleast_1d(compat.psislw(lp.T)[1]).astype(float)
    return {"lpd": logsumexp(lp, axis=0) - np.log(S), "mcse": mcse, "pareto_k": k}


# ---------------------------------------------------------------------------
# diagnostics and predictive checks
# ---------------------------------------------------------------------------
def diagnostics(idata, var_names=None) -> dict:
    """Convergence summary of a fit: max R-hat, min bulk/tail ESS, divergences.

    Deterministic variables and nutpie's transformed copies are excluded.

    Parameters
    ----------
    idata : arviz.InferenceData
    var_names : list of str, optional
        Variables to check (default: the free parameters).

    Returns
    -------
    dict
        ``rhat_max``, ``ess_bulk_min``, ``ess_tail_min``, ``divergences``, ``n_draws`` and ``ok``
        (R-hat <= 1.01, bulk ESS >= 400, no divergence).
    """
    import arviz as az

    post = compat.group(idata, "posterior")
    # Free parameters only: no deterministics, no nutpie's transformed copies.
    names = var_names or [v for v in post.data_vars if not v.endswith("__")]
    if not names:
        return {"rhat_max": float("nan"), "ess_bulk_min": float("nan"), "ess_tail_min": float("nan"),
                "divergences": 0, "n_draws": 0, "ok": True}
    rhat = az.rhat(post, var_names=names)
    ess_b = az.ess(post, var_names=names, method="bulk")
    ess_t = az.ess(post, var_names=names, method="tail")
    mx = lambda ds, f: float(f([f(ds[v].values) for v in ds.data_vars]))  # noqa: E731
    div = int(idata.sample_stats["diverging"].values.sum()) if "sample_stats" in compat.groups(idata) else 0
    out = {"rhat_max": mx(rhat, np.max), "ess_bulk_min": mx(ess_b, np.min), "ess_tail_min": mx(ess_t, np.min),
           "divergences": div, "n_draws": int(post.sizes["chain"] * post.sizes["draw"])}
    out["ok"] = bool(out["rhat_max"] <= RHAT_MAX and out["ess_bulk_min"] >= ESS_MIN and div == 0)
    return out


def predictive_checks(fit: EnvelopeFit) -> dict:
    """Prior and posterior predictive checks on whitened squared residuals.

    Statistics per frame: mean of ``log |z|^2`` (overall envelope width) and its
    correlation with the cue (does width follow the cue?).

    Parameters
    ----------
    fit : EnvelopeFit
        Fitted with ``predictive > 0``.

    Returns
    -------
    dict
        Per statistic the observed values and the tail probabilities ``P(T_rep >= T_obs)`` under the
        prior and posterior predictive (lists over frames; values near 0 or 1 flag misfit), plus
        ``prior_scale2_5_95``, the prior predictive 5-95% range of the variance factor.
    """
    idata = fit.idata
    if "posterior_predictive" not in compat.groups(idata):
        raise CuebenchError("fit has no predictive draws (fit with predictive > 0)")
    J = fit.data.z.shape[1]
    cue = np.moveaxis(fit.data.cue, 1, 0).reshape(J, -1)                    # (frame, demo*time)
    cue = cue - cue.mean(1, keepdims=True)

    def stats(zz):                     # zz (..., demo, frame, time, dim)
        lq = np.log(np.einsum("...njtd,...njtd->...njt", zz, zz))
        lq = np.moveaxis(lq, -2, -3).reshape(lq.shape[:-3] + (J, -1))       # (..., frame, demo*time)
        m = lq.mean(-1)
        x = lq - m[..., None]
        corr = (x * cue).sum(-1) / (np.sqrt((x ** 2).sum(-1) * (cue ** 2).sum(-1)) + 1e-300)
        return m, corr

    obs = idata.observed_data["z"].values
    m_obs, c_obs = stats(obs)
    out = {"frame": list(range(J)), "mean_log_q_obs": m_obs.tolist(), "cue_corr_obs": c_obs.tolist()}
    for group in ("prior_predictive", "posterior_predictive"):
        if group not in compat.groups(idata):
            continue
        rep = idata[group]["z"].values
        rep = rep.reshape((-1,) + rep.shape[2:])
        m_rep, c_rep = stats(rep)
        key = group.split("_")[0]
        out[f"p_mean_log_q_{key}"] = (m_rep >= m_obs).mean(0).tolist()
        out[f"p_cue_corr_{key}"] = (c_rep >= c_obs).mean(0).tolist()
    if "prior" in compat.groups(idata):
        pri = compat.group(idata, "prior")
        fake = xr.Dataset({k: pri[k] for k in pri.data_vars if k in idata.posterior})
        ls = _log_scale(fake, fit.spec, fit.data.tau, fit.data.cue_mean)
        q = np.quantile(np.exp(2 * ls), [0.05, 0.95])
        out["prior_scale2_5_95"] = [float(q[0]), float(q[1])]
    return out


# ---------------------------------------------------------------------------
# calibration across sessions (model (c))
# ---------------------------------------------------------------------------
@dataclass
class Calibration:
    """Hierarchical fit over sessions and the prior it implies for a new session.

    Parameters
    ----------
    prior : CuePrior
        The predictive of ``b`` for a new session.
    idata : arviz.InferenceData
    spec : EnvelopeSpec
    seconds : float, default=0.0
        Wall time of the fit.
    """

    prior: CuePrior
    idata: object
    spec: EnvelopeSpec
    seconds: float = 0.0

    def diagnostics(self) -> dict:
        """Convergence summary of the fit (:func:`diagnostics`).

        Returns
        -------
        diagnostics : dict
        """
        return diagnostics(self.idata)

    def save(self, idata_path=None, prior_path=None):
        """Write the InferenceData (NetCDF) and/or the prior (JSON), atomically.

        Parameters
        ----------
        idata_path : str or Path, optional
        prior_path : str or Path, optional

        Returns
        -------
        paths : dict
            ``{"idata": Path, "prior": Path}`` for what was written.
        """
        out = {}
        if idata_path is not None:
            out["idata"] = write_netcdf(self.idata, idata_path)
        if prior_path is not None:
            out["prior"] = self.prior.save(prior_path)
        return out


def calibrate(sessions, spec: EnvelopeSpec = MODEL_A, draws: int = 1000, tune: int = 1000, chains: int = 4,
              cores: int | None = None, seed: int = 0, target_accept: float = 0.95, sampler: str = "auto",
              source: str = "calibrated") -> Calibration:
    """Learn the cue-tightness relation across sessions (model (c)).

    Parameters
    ----------
    sessions : list of EnvelopeData
        Sessions where cross-situational statistics are informative (expert
        teachers, several seeds or layouts); at least 2.
    spec : EnvelopeSpec
        With ``link="log-linear"``.
    draws, tune, chains, target_accept : int, int, int, float
        Four chains by default (R-hat over two is too noisy to gate on) at 0.95; with the session
        effects non-centred the report's expert sessions converge there (``prior.extra["diagnostics"]``
        records it), where the centred form had divergences even at 0.995.
    cores : int, optional
        Chains sampled at once (default one per core); the draws do not depend on it.
    seed : int, default=0
        Sampler seed, and the seed of the draws of ``b_new``.
    sampler : {"auto", "nutpie", "pymc"}, default="auto"
        "auto": :func:`default_sampler`.
    source : str, default="calibrated"
        Recorded in the prior (:attr:`CuePrior.source`).

    Returns
    -------
    Calibration
        ``prior``: Normal moment-matched to the predictive of ``b`` for a new
        session, ``b_new ~ N(mu_b, tau_b)`` integrated over the posterior.
    """
    sessions = list(sessions) if not isinstance(sessions, EnvelopeData) else [sessions]
    if len(sessions) < 2:
        raise CuebenchError(f"sessions: calibration needs at least 2 sessions, got {len(sessions)}")
    if not all(isinstance(s, EnvelopeData) for s in sessions):
        raise CuebenchError("sessions: expected EnvelopeData items from cuebench.models.bayesian.bayes.prepare(...)")
    if spec.link != "log-linear":
        raise CuebenchError("calibrate: needs the log-linear cue link (a cue coefficient to calibrate)")
    t0 = _time.perf_counter()
    model = build_model(sessions, spec)
    idata = _sample(model, draws, tune, chains, cores, seed, target_accept, sampler,
                    kernel=(sessions, spec, CuePrior()))
    mu = idata.posterior["mu_b"].values.reshape(-1)
    tb = idata.posterior["tau_b"].values.reshape(-1)
    rng = np.random.default_rng(seed)
    b_new = rng.normal(mu, tb)
    per = idata.posterior["b_session"].values.reshape(-1, len(sessions))
    prior = CuePrior(float(b_new.mean()), float(b_new.std(ddof=1)), source, len(sessions),
                     {"mu_b_mean": float(mu.mean()), "tau_b_mean": float(tb.mean()),
                      "b_session_mean": per.mean(0).tolist(), "b_session_sd": per.std(0, ddof=1).tolist(),
                      "diagnostics": diagnostics(idata)})
    idata.posterior.attrs.update({"cuebench_spec": json.dumps(asdict(spec)),
                                  "cuebench_calibrated_prior": json.dumps(prior.to_dict())})
    return Calibration(prior, idata, spec, _time.perf_counter() - t0)


# ---------------------------------------------------------------------------
# synthetic sessions with a known cue effect
# ---------------------------------------------------------------------------
def simulate_session(rng: np.random.Generator, n_demos: int = 5, n_frames: int = 2, n_steps: int = 200,
                     b: float = -1.0, a=None, smooth_amp: float = 0.3, jitter: float = 0.08, dim: int = 3):
    """A synthetic session whose true cue effect ``b`` is known.

    Each demonstration's joint cue is a bump per frame at a demonstration-specific
    time (centre jittered by ``jitter`` of the duration); the GMR covariance is a
    smooth SPD field; deviations are drawn with ``log s = a_j + b c + f_j(t)``,
    ``f_j`` a sum of two random sinusoids of amplitude ``smooth_amp``.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_demos, n_frames, n_steps : int, default=5, 2, 200
    b : float, default=-1.0
        True cue coefficient.
    a : float or array-like of shape (n_frames,), optional
        True per-frame intercepts (default 0).
    smooth_amp : float, default=0.3
    jitter : float, default=0.08
        Spread of the cue bumps' centres, as a fraction of the duration.
    dim : int, default=3
        D.

    Returns
    -------
    dict
        ``x`` (demo, frame, time, D), ``mean`` (frame, time, D), ``cov`` (frame, time, D, D),
        ``cue`` (demo, frame, time), ``time`` (time,) over 0..8 s, ``log_s`` (demo, frame, time).
    """
    T, J, N = int(n_steps), int(n_frames), int(n_demos)
    tau = np.linspace(0, 1, T)
    a = np.zeros(J) if a is None else np.broadcast_to(np.asarray(a, float), (J,))
    centres = np.linspace(0.3, 0.7, J)[None, :] + jitter * rng.standard_normal((N, J))
    width = 0.06
    cue = np.exp(-0.5 * ((tau[None, None, :] - centres[..., None]) / width) ** 2)
    cue *= rng.uniform(0.7, 1.0, (N, J, 1))
    freq = rng.uniform(0.5, 1.5, (J, 2))
    phase = rng.uniform(0, 2 * np.pi, (J, 2))
    f = smooth_amp * np.sin(2 * np.pi * freq[..., None] * tau + phase[..., None]).mean(1)  # (J, T)
    log_s = a[None, :, None] + b * cue + f[None]
    mean = np.stack([np.stack([np.sin(2 * np.pi * (k + 1) * tau / 3 + j) * 0.1 for k in range(dim)], -1)
                     for j in range(J)])
    A = rng.standard_normal((J, dim, dim)) * 0.02
    base = A @ np.swapaxes(A, 1, 2) + 1e-4 * np.eye(dim)
    width_t = 1.0 + 0.5 * np.sin(2 * np.pi * tau)[None, :, None, None]
    cov = base[:, None] * width_t
    chol = np.linalg.cholesky(cov)
    eps = rng.standard_normal((N, J, T, dim))
    x = mean[None] + np.exp(log_s)[..., None] * np.einsum("jtab,njtb->njta", chol, eps)
    return {"x": x, "mean": mean, "cov": cov, "cue": cue, "time": tau * 8.0, "log_s": log_s}

"""The Bayesian cue models behind one interface, in one registry keyed by the letters ``a``..``d``.

Each model is fitted to one session's envelope inputs (:class:`Session`) and gives the variance
factor per object frame and time step that reproduction multiplies the GMR covariances by (Eq. 3's
``1 - alpha pbar^G pbar^S`` is the paper's own), held-out log predictive densities, its envelope
and its sampler diagnostics. ``a``: hierarchical envelope model; ``b``: NIW cue-informed GMM
components; ``c``: ``a`` with a prior calibrated across sessions; ``d``: envelope shape against
the cue across sessions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bayes import ALPHA_ESTIMATED, MODEL_A, CuePrior, EnvelopeSpec, envelope_logpdf, fit_envelope, \
    log_mean_exp, predictive_log_density_draws, prepare
from .bayes_niw import niw_envelope
from ..common.errors import CuebenchError

#: Letter -> display name (the comparison table's row labels).
CUE_MODELS = {"a": "(a) generic", "b": "(b) NIW", "c": "(a) calibrated", "d": "(d) shape"}


@dataclass
class Session:
    """One session's envelope inputs.

    Parameters
    ----------
    x : ndarray of shape (demo, frame, time, D)
        Demonstrations in each object frame.
    mean : ndarray of shape (frame, time, D)
    cov : ndarray of shape (frame, time, D, D)
        GMR envelope fitted to ``x``.
    cue : ndarray of shape (demo, frame, time)
        Joint cue per demonstration, in [0, 1].
    time : ndarray of shape (time,)
    joint : ndarray of shape (time, frame), optional
        The cue reproduction uses (Eq. 3's product of means); None: each model's own default.
    n_components : int, optional
        Mixture size for model ``b``.
    covariance : {"paper", "total"}, default="paper"
        GMR covariance mode, for model ``b``.
    """
    x: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    cue: np.ndarray
    time: np.ndarray
    joint: np.ndarray | None = None
    n_components: int | None = None
    covariance: str = "paper"

    def envelope_data(self):
        """The session as checked envelope-model inputs (:func:`cuebench.models.bayesian.bayes.prepare`).

        Returns
        -------
        data : EnvelopeData
        """
        return prepare(self.x, self.mean, self.cov, self.cue, self.time)

    def test_data(self, x_test, cue_test):
        """Held-out demonstrations on this session's GMR envelope, as envelope-model inputs.

        Parameters
        ----------
        x_test : array-like of shape (demo, frame, time, D)
        cue_test : array-like of shape (demo, frame, time)

        Returns
        -------
        data : EnvelopeData
        """
        return prepare(x_test, self.mean, self.cov, cue_test, self.time, min_demos=1)


def plugin_log_predictive(session: Session, x_test, cue_test, mean=None, cov=None) -> np.ndarray:
    """Log density of whole test demonstrations under a fixed Gaussian envelope (no cue model).

    Parameters
    ----------
    session : Session
    x_test : array-like of shape (demo, frame, time, D)
    cue_test : array-like of shape (demo, frame, time)
    mean : ndarray of shape (frame, time, D), optional
    cov : ndarray of shape (frame, time, D, D), optional
        The envelope (default: the session's GMR envelope).

    Returns
    -------
    log_density : ndarray of shape (demo,)
    """
    mean = session.mean if mean is None else mean
    cov = session.cov if cov is None else cov
    test = prepare(x_test, mean, cov, cue_test, session.time, min_demos=1)
    return envelope_logpdf(test, 1.0).sum(axis=(1, 2))


class EnvelopeFitted:
    """Models ``a`` / ``c`` (and "alpha estimated"): a NUTS fit of the envelope model.

    Parameters
    ----------
    session : Session
    spec : EnvelopeSpec
    prior : CuePrior
    part : {"all", "cue"}
        Which part of ``log s`` the reproduction factor keeps
        (:meth:`cuebench.models.bayesian.bayes.EnvelopeFit.log_scale_draws`).
    fit_kwargs : dict
        For :func:`cuebench.models.bayesian.bayes.fit_envelope`.

    Attributes
    ----------
    fit : EnvelopeFit
    scale : ndarray of shape (frame, time)
        Posterior mean of ``s^2`` at the session's ``joint`` cue (or the demonstrations' mean cue).
    """

    def __init__(self, session: Session, spec: EnvelopeSpec, prior: CuePrior, part: str, fit_kwargs: dict):
        self.session, self.part = session, part
        self.fit = fit_envelope(session.envelope_data(), spec, prior, **fit_kwargs)
        joint = session.joint
        self.scale = np.asarray(self.fit.covariance_scale(None if joint is None else joint.T, part=part))

    def envelope(self):
        """The envelope reproduction would use.

        Returns
        -------
        mean : ndarray of shape (frame, time, D)
        cov : ndarray of shape (frame, time, D, D)
        """
        return self.session.mean, self.session.cov * self.scale[..., None, None]

    def log_predictive(self, x_test, cue_test) -> np.ndarray:
        """Held-out log predictive density of each whole test demonstration, in nats.

        Parameters
        ----------
        x_test : array-like of shape (demo, frame, time, D)
        cue_test : array-like of shape (demo, frame, time)

        Returns
        -------
        lpd : ndarray of shape (demo,)
        """
        return log_mean_exp(self.log_predictive_draws(x_test, cue_test))["lpd"]

    def log_predictive_draws(self, x_test, cue_test) -> np.ndarray:
        """Per posterior draw, the log density of each whole test demonstration.

        Parameters
        ----------
        x_test : array-like of shape (demo, frame, time, D)
        cue_test : array-like of shape (demo, frame, time)

        Returns
        -------
        lp : ndarray of shape (n_draws, demo)
        """
        joint = self.session.joint
        return predictive_log_density_draws(self.fit, self.session.test_data(x_test, cue_test),
                                            cue=None if joint is None else joint.T)

    @property
    def diagnostics(self) -> dict:
        d = self.fit.diagnostics()
        return {"rhat_max": d["rhat_max"], "ess_bulk_min": d["ess_bulk_min"], "divergences": d["divergences"],
                "fit_seconds": self.fit.seconds}


class NIWFitted:
    """Model ``b``: cue-informed NIW mixtures; the factor is the trace ratio of its GMR covariances to the plain.

    Parameters
    ----------
    session : Session
        With ``n_components``.
    niw_kwargs : dict
        For :func:`cuebench.models.bayesian.bayes_niw.niw_envelope`.

    Attributes
    ----------
    scale : ndarray of shape (frame, time)
    """

    diagnostics = None

    def __init__(self, session: Session, niw_kwargs: dict):
        if session.n_components is None:
            raise CuebenchError("model b: the session needs n_components")
        self.session = session
        self.mean_b, self.cov_b, _ = niw_envelope(session.x, session.time, session.cue,
                                                  n_components=int(session.n_components),
                                                  covariance=session.covariance, **niw_kwargs)
        self.scale = np.trace(self.cov_b, axis1=2, axis2=3) / np.trace(session.cov, axis1=2, axis2=3)

    def envelope(self):
        """The envelope reproduction would use.

        Returns
        -------
        mean : ndarray of shape (frame, time, D)
        cov : ndarray of shape (frame, time, D, D)
        """
        return self.mean_b, self.cov_b

    def log_predictive(self, x_test, cue_test) -> np.ndarray:
        """Held-out log predictive density of each whole test demonstration, in nats.

        Parameters
        ----------
        x_test : array-like of shape (demo, frame, time, D)
        cue_test : array-like of shape (demo, frame, time)

        Returns
        -------
        lpd : ndarray of shape (demo,)
        """
        return plugin_log_predictive(self.session, x_test, cue_test, self.mean_b, self.cov_b)


class ShapeFitted:
    """Model ``d``: no fit on the session; the relation learned across expert sessions is applied to its cue.

    Parameters
    ----------
    session : Session
        With ``joint``.
    shape_prior : ShapePrior
    draws : int
        Draws of ``b`` used for the predictive density, >= 1.

    Attributes
    ----------
    scale : ndarray of shape (frame, time)
        ``shape_prior.factor`` at the session's joint cue.
    """

    diagnostics = None

    def __init__(self, session: Session, shape_prior, draws: int):
        if session.joint is None:
            raise CuebenchError("model d: the session needs the joint cue (time, frame)")
        if int(draws) < 1:
            raise CuebenchError(f"shape_draws: need at least 1 draw, got {draws}")
        self.session, self.prior, self.draws = session, shape_prior, int(draws)
        self.scale = np.asarray(shape_prior.factor(session.joint.T))

    def envelope(self):
        """The envelope reproduction would use.

        Returns
        -------
        mean : ndarray of shape (frame, time, D)
        cov : ndarray of shape (frame, time, D, D)
        """
        return self.session.mean, self.session.cov * self.scale[..., None, None]

    def log_predictive(self, x_test, cue_test) -> np.ndarray:
        """Held-out log predictive density of each whole test demonstration, in nats.

        Parameters
        ----------
        x_test : array-like of shape (demo, frame, time, D)
        cue_test : array-like of shape (demo, frame, time)

        Returns
        -------
        lpd : ndarray of shape (demo,)
        """
        return log_mean_exp(self.log_predictive_draws(x_test, cue_test))["lpd"]      # (demo,)

    def log_predictive_draws(self, x_test, cue_test) -> np.ndarray:
        """Per draw of ``b`` (at most ``draws``, evenly spaced), the log density of each whole test demonstration.

        Parameters
        ----------
        x_test : array-like of shape (demo, frame, time, D)
        cue_test : array-like of shape (demo, frame, time)

        Returns
        -------
        lp : ndarray of shape (n_draws, demo)
        """
        b = np.asarray(self.prior.b_draws, float).ravel()
        b = b[np.linspace(0, b.size - 1, min(self.draws, b.size)).astype(int)]
        s2 = np.exp(2.0 * b[:, None, None] * self.session.joint.T[None])              # (S, frame, time)
        return envelope_logpdf(self.session.test_data(x_test, cue_test), s2[:, None]).sum(axis=(2, 3))


def make(letter: str, *, cue_prior: CuePrior | None = None, shape_prior=None, fit_kwargs=None, niw_kwargs=None,
         part: str = "all", shape_draws: int = 400):
    """A fitter ``session -> fitted model`` for one cue model.

    Parameters
    ----------
    letter : {"a", "b", "c", "d", "alpha estimated"}
    cue_prior : CuePrior, optional
        Required for ``c`` (a calibrated prior).
    shape_prior : ShapePrior, optional
        Required for ``d``.
    fit_kwargs : dict, optional
        For :func:`cuebench.models.bayesian.bayes.fit_envelope` (``a``, ``c``).
    niw_kwargs : dict, optional
        For :func:`cuebench.models.bayesian.bayes_niw.niw_envelope` (``b``).
    part : {"all", "cue"}, default="all"
        The envelope factor's part (:meth:`cuebench.models.bayesian.bayes.EnvelopeFit.covariance_scale`).
    shape_draws : int, default=400
        Draws of ``b`` for model ``d``'s predictive density.

    Returns
    -------
    fitter : callable ``(Session) -> EnvelopeFitted | NIWFitted | ShapeFitted``
    """
    fit_kwargs, niw_kwargs = dict(fit_kwargs or {}), dict(niw_kwargs or {})
    if letter == "a":
        return lambda s: EnvelopeFitted(s, MODEL_A, CuePrior(), part, fit_kwargs)
    if letter == "alpha estimated":
        return lambda s: EnvelopeFitted(s, ALPHA_ESTIMATED, CuePrior(), part, fit_kwargs)
    if letter == "c":
        if cue_prior is None:
            raise CuebenchError("model c needs a calibrated CuePrior (cuebench.models.bayesian.bayes.calibrate)")
        return lambda s: EnvelopeFitted(s, MODEL_A, cue_prior, part, fit_kwargs)
    if letter == "b":
        return lambda s: NIWFitted(s, niw_kwargs)
    if letter == "d":
        if shape_prior is None:
            raise CuebenchError("model d needs a ShapePrior (cuebench.models.bayesian.bayes_shape.calibrate_shape)")
        return lambda s: ShapeFitted(s, shape_prior, shape_draws)
    raise CuebenchError(f"cue model: expected one of {sorted(CUE_MODELS)}, got {letter!r}")

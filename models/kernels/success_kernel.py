"""The success model's log density and gradient as one compiled function, sampled by nutpie without a compile.

The log density of :func:`cuebench.models.success_analysis.success.build_model` in PyMC's unconstrained coordinates,
written out with its gradient (tested equal to PyMC's) as a ``numba.cfunc`` with nutpie's C
signature; the outcomes enter as data, so one compiled function serves every experiment.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from ..common import compat
from ..common.errors import CuebenchError
from .nutpie_cfunc import EXPAND_SIGNATURE, LOGP_SIGNATURE, cfunc, deliver, jit

LOG_2PI = math.log(2.0 * math.pi)
#: Above ``OVERFLOW_LOGIT / C`` a logit could overflow the product of ``C`` factors ``1 + e^eta``.
OVERFLOW_LOGIT = 600.0
#: Coordinates whose exponential alone could overflow take the stable path too.
EXP_SAFE = 300.0
HEADER = 5   # user data: C, S, M, beta_sd, sigma_sd, then y summed over (session, situation) and over conditions


@jit
def zero_sum(f):
    """PyMC's ``ZeroSumTransform.backward`` on one axis: ``S - 1`` free values to ``S`` values summing to 0.

    Parameters
    ----------
    f : ndarray of shape (S - 1,)

    Returns
    -------
    w : ndarray of shape (S,)
    """
    n = f.shape[0] + 1
    s = 0.0
    for i in range(n - 1):
        s += f[i]
    norm = s / (math.sqrt(n) + n)
    w = np.empty(n)
    for i in range(n - 1):
        w[i] = f[i] - norm
    w[n - 1] = -s / math.sqrt(n)
    return w


@jit
def _episode_terms(eta):
    """``(softplus(eta), expit(eta))`` in the stable form."""
    e = math.exp(-abs(eta))
    if eta >= 0:
        return eta + math.log1p(e), 1.0 / (1.0 + e)
    return math.log1p(e), e / (1.0 + e)


@jit
def _likelihood(gamma, t, y_sj, grad_gamma, r_sj):
    """Bernoulli-logit log-likelihood of logits ``gamma[c] + t[s, j]`` minus its linear part ``sum y eta``;
    adds ``sum_sj p`` to ``grad_gamma`` (C,) and writes ``r_sj = y_sj - sum_c p`` (S, M)."""
    C = gamma.shape[0]
    S, M = t.shape
    gmax, gabs = -np.inf, 0.0
    for c in range(C):
        gmax, gabs = max(gmax, gamma[c]), max(gabs, abs(gamma[c]))
    E = np.exp(gamma) if gabs < EXP_SAFE else np.empty(0)
    soft = 0.0
    for s in range(S):
        for j in range(M):
            tv = t[s, j]
            ps = 0.0
            if gabs < EXP_SAFE and abs(tv) < EXP_SAFE and gmax + tv < OVERFLOW_LOGIT / C:
                T = math.exp(tv)
                prod = 1.0
                for c in range(C):
                    a = E[c] * T
                    prod *= 1.0 + a
                    p = a / (1.0 + a)
                    grad_gamma[c] += p
                    ps += p
                soft += math.log(prod)
            else:
                for c in range(C):
                    sp, p = _episode_terms(gamma[c] + tv)
                    soft += sp
                    grad_gamma[c] += p
                    ps += p
            r_sj[s, j] = y_sj[s, j] - ps
    return -soft


@jit
def log_density(x, C, S, M, y_c, y_sj, beta_sd, sigma_sd):
    """Log density (PyMC's ``model.logp()``, every constant included) and its gradient at ``x``.

    Parameters
    ----------
    x : ndarray of shape (2 + C + (S - 1) + S * M,)
        ``(log sigma_session, log sigma_situation, gamma (C), zero-sum free values (S - 1),
        z_situation (S * M, row-major))``.
    C, S, M : int
        Conditions, sessions, situations.
    y_c : ndarray of shape (C,)
        Outcomes summed over (session, situation).
    y_sj : ndarray of shape (S, M)
        Outcomes summed over conditions.
    beta_sd, sigma_sd : float
        The prior scales.

    Returns
    -------
    logp : float
    grad : ndarray of the shape of ``x``
    """
    n = x.shape[0]
    ls, lj = x[0], x[1]
    ss, sj = math.exp(ls), math.exp(lj)
    gamma = x[2:2 + C]
    f = x[2 + C:1 + C + S]
    z = x[1 + C + S:].reshape((S, M))
    w = zero_sum(f)
    t = np.empty((S, M))
    lin = 0.0
    for s in range(S):
        for j in range(M):
            t[s, j] = ss * w[s] + sj * z[s, j]
            lin += y_sj[s, j] * t[s, j]
    g = np.zeros(n)
    p_c = np.zeros(C)
    r = np.empty((S, M))
    lp = lin + _likelihood(gamma, t, y_sj, p_c, r)
    # the levels' prior MvNormal(0, b I + a J) (cuebench.models.success_analysis.success.level_prior_logp)
    b, a = beta_sd * beta_sd, ss * ss / S
    G, gg = 0.0, 0.0
    for c in range(C):
        lp += y_c[c] * gamma[c]
        G += gamma[c]
        gg += gamma[c] * gamma[c]
    d = b + a * C
    lp -= 0.5 * ((gg - a / d * G * G) / b + (C - 1) * math.log(b) + math.log(d) + C * LOG_2PI)
    for c in range(C):
        g[2 + c] = y_c[c] - p_c[c] - (gamma[c] - a / d * G) / b
    # HalfNormal(sigma_sd) on both scales, with the log transform's Jacobian
    lp += 2.0 * (0.5 * math.log(2.0 / math.pi) - math.log(sigma_sd)) + ls + lj
    lp -= 0.5 * ((ss / sigma_sd) ** 2 + (sj / sigma_sd) ** 2)
    # ZeroSumNormal(1) (S - 1 degrees of freedom, an orthonormal transform) and Normal(0, 1) situations
    ff, zz, zr, wR = 0.0, 0.0, 0.0, 0.0
    R = np.zeros(S)
    for s in range(S):
        for j in range(M):
            zz += z[s, j] * z[s, j]
            zr += z[s, j] * r[s, j]
            R[s] += r[s, j]
            g[1 + C + S + s * M + j] = sj * r[s, j] - z[s, j]
        wR += w[s] * R[s]
    for i in range(S - 1):
        ff += f[i] * f[i]
    lp -= 0.5 * (ff + zz + (S - 1 + S * M) * LOG_2PI)
    # through the zero-sum transform: d w_i / d f_k = delta_ik - 1/(sqrt S + S) (i < S-1), -1/sqrt S (i = S-1)
    R_head = 0.0
    for i in range(S - 1):
        R_head += R[i]
    for k in range(S - 1):
        g[2 + C + k] = ss * (R[k] - R_head / (math.sqrt(S) + S) - R[S - 1] / math.sqrt(S)) - f[k]
    g[0] = ss * wR + (0.5 * G * G / (d * d) - 0.5 * C / d) * 2.0 * a - (ss / sigma_sd) ** 2 + 1.0
    g[1] = sj * zr - (sj / sigma_sd) ** 2 + 1.0
    return lp, g


@jit
def _n_dim(C, S, M):
    return 2 + C + S - 1 + S * M


@cfunc(LOGP_SIGNATURE)
def _c_logp(dim, x_, grad_, logp_, data_):
    """nutpie's logp signature (:mod:`cuebench.models.kernels.nutpie_cfunc`)."""
    head = numba.carray(data_, (HEADER,))
    C, S, M = int(head[0]), int(head[1]), int(head[2])
    n = _n_dim(C, S, M)
    if dim != n:
        return -1
    data = numba.carray(data_, (HEADER + C + S * M,))
    x, grad = numba.carray(x_, (n,)), numba.carray(grad_, (n,))
    lp, g = log_density(x, C, S, M, data[HEADER:HEADER + C], data[HEADER + C:].reshape((S, M)), head[3], head[4])
    return deliver(lp, g, grad, logp_)


@cfunc(EXPAND_SIGNATURE)
def _c_expand(dim, n_expanded, x_, out_, data_):
    """The model's variables from a point: both sigmas, gamma, w_session (S, summing to 0), z_situation."""
    head = numba.carray(data_, (HEADER,))
    C, S, M = int(head[0]), int(head[1]), int(head[2])
    n = _n_dim(C, S, M)
    if dim != n or n_expanded != n + 1:
        return -1
    x, out = numba.carray(x_, (n,)), numba.carray(out_, (n + 1,))
    out[0], out[1] = math.exp(x[0]), math.exp(x[1])
    out[2:2 + C] = x[2:2 + C]
    out[2 + C:2 + C + S] = zero_sum(x[2 + C:1 + C + S])
    out[2 + C + S:] = x[1 + C + S:]
    return 0


NAMES = ("sigma_session", "sigma_situation", "gamma", "w_session", "z_situation")


def user_data(y, beta_sd: float, sigma_sd: float) -> np.ndarray:
    """The data the compiled functions read: header, ``y`` summed over (session, situation) and over conditions.

    Parameters
    ----------
    y : array-like of shape (C, S, M)
        0/1 outcomes, at least 2 sessions.
    beta_sd, sigma_sd : float

    Returns
    -------
    data : ndarray of shape (5 + C + S * M,)
        ``(C, S, M, beta_sd, sigma_sd, y_c..., y_sj...)``.
    """
    y = np.asarray(y, dtype=np.float64)
    if y.ndim != 3 or min(y.shape) < 1 or y.shape[1] < 2:
        raise CuebenchError(f"outcomes: expected (condition, session >= 2, situation), got shape {y.shape}")
    C, S, M = y.shape
    return np.ascontiguousarray(np.concatenate([[C, S, M, beta_sd, sigma_sd], y.sum(axis=(1, 2)), y.sum(axis=0).ravel()]))


def log_density_of(x, y, beta_sd: float, sigma_sd: float):
    """:func:`log_density` for outcomes ``y``.

    Parameters
    ----------
    x : array-like of shape (2 + C + (S - 1) + S * M,)
    y : array-like of shape (C, S, M)
    beta_sd, sigma_sd : float

    Returns
    -------
    logp : float
    grad : ndarray of the shape of ``x``
    """
    y = np.asarray(y, dtype=np.float64)
    C, S, M = y.shape
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.shape != (_n_dim(C, S, M),):
        raise CuebenchError(f"point: expected {_n_dim(C, S, M)} coordinates, got shape {x.shape}")
    return log_density(x, C, S, M, y.sum(axis=(1, 2)), y.sum(axis=0), float(beta_sd), float(sigma_sd))


def nutpie_model(y, beta_sd: float, sigma_sd: float):
    """A nutpie model of outcomes ``y`` for ``nutpie.sample`` (no compile: the functions above).

    Chains start at ``uniform(-1, 1)`` in every unconstrained coordinate (as PyMC's jitter around
    a zero initial point), drawn from the seed nutpie passes per chain.

    Parameters
    ----------
    y : array-like of shape (C, S, M)
    beta_sd, sigma_sd : float

    Returns
    -------
    model : nutpie.compile_pymc.CompiledPyMCModel
    """
    data = user_data(y, beta_sd, sigma_sd)
    C, S, M = (int(v) for v in data[:3])
    n = _n_dim(C, S, M)
    shapes = [(), (), (C,), (S,), (S, M)]
    ends = np.cumsum([int(np.prod(s)) for s in shapes])
    slices = [slice(int(e - np.prod(s)), int(e)) for e, s in zip(ends, shapes)]

    def initial_point(seed):
        return np.random.default_rng(seed).uniform(-1.0, 1.0, n)

    return compat.nutpie_compiled_model(
        _n_dim=n, dims={"gamma": ("condition",), "w_session": ("session",), "z_situation": ("session", "situation")},
        _coords={"condition": np.arange(C), "session": np.arange(S), "situation": np.arange(M)},
        _shapes=dict(zip(NAMES, shapes)), compiled_logp_func=_c_logp, compiled_expand_func=_c_expand,
        initial_point_func=initial_point, shared_data={}, user_data=data, n_expanded=n + 1,
        shape_info=(list(NAMES), slices, shapes), logp_func=None, expand_func=None)


def expand(x, y) -> dict:
    """The model's variables at point ``x`` (as the sampler records them), for tests.

    Parameters
    ----------
    x : array-like of shape (2 + C + (S - 1) + S * M,)
    y : array-like of shape (C, S, M)

    Returns
    -------
    dict
        ``sigma_session``, ``sigma_situation``, ``gamma`` (C,), ``w_session`` (S,), ``z_situation`` (S, M).
    """
    C, S, M = (int(v) for v in user_data(y, 1.0, 1.0)[:3])   # checks y's shape
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (_n_dim(C, S, M),):
        raise CuebenchError(f"point: expected {_n_dim(C, S, M)} coordinates, got shape {x.shape}")
    return {"sigma_session": np.exp(x[0]), "sigma_situation": np.exp(x[1]), "gamma": x[2:2 + C].copy(),
            "w_session": zero_sum(np.ascontiguousarray(x[2 + C:1 + C + S])), "z_situation": x[1 + C + S:].reshape(S, M)}


__all__ = ["log_density", "log_density_of", "nutpie_model", "user_data", "zero_sum", "expand", "NAMES"]

"""The envelope model's log density and gradient as one compiled function, sampled by nutpie without a compile.

The log density of :func:`cuebench.models.bayesian.bayes.build_model` in PyMC's unconstrained coordinates and
order, written out with its gradient (tested equal to PyMC's) for the random-walk smooth term or
none, as a ``numba.cfunc`` with nutpie's C signature; other specifications are sampled from the
PyMC model (:func:`supports`).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from ..common import compat
from ..common.errors import CuebenchError
from .nutpie_cfunc import EXPAND_SIGNATURE, LOGP_SIGNATURE, cfunc, deliver, jit
from .smooth_bases import rw_basis

LOG_2PI = math.log(2.0 * math.pi)
HEADER = 14
RW_SD = 0.3                  # sigma_rw ~ HalfNormal(0.3) (cuebench.models.bayesian.bayes)
TAU_B = (2.0, 10.0)          # tau_b ~ Gamma(2, 10)


@jit
def _layout(data):
    """Header fields and the offsets of the coordinates' blocks (-1: absent)."""
    ns, J, K = int(data[0]), int(data[1]), int(data[3])
    loglin, has_a, rw, alpha_free = data[5] == 0.0, data[6] != 0.0, data[7] != 0.0, data[8] != 0.0
    i, ia, ib, imu, itau, iraw, ial, isig, ist = 0, -1, -1, -1, -1, -1, -1, -1, -1
    if has_a:
        ia, i = i, i + ns * J
    if loglin:
        if ns == 1:
            ib, i = i, i + 1
        else:
            imu, itau, iraw, i = i, i + 1, i + 2, i + 2 + ns
    elif alpha_free:
        ial, i = i, i + 1
    if rw:
        isig, ist, i = i, i + 1, i + 1 + ns * J * K
    return i, ia, ib, imu, itau, iraw, ial, isig, ist


@jit
def _softplus(u):
    return max(u, 0.0) + math.log1p(math.exp(-abs(u)))


@jit
def _walk(steps, sigma, knot, wts, f):
    """``f (T,) = phi @ (w - mean w)`` with ``w = cumsum(sigma * steps)``; ``phi`` as its two weights per step
    (``wts[t]`` on knots ``knot[t]`` and ``knot[t] + 1``: linear interpolation)."""
    K = steps.shape[0]
    w = np.empty(K + 1)
    acc = 0.0
    for k in range(K):
        acc += sigma * steps[k]
        w[k] = acc
    w[:K] -= w[:K].mean()
    w[K] = 0.0   # the right neighbour of the last knot carries weight 0
    for t in range(f.shape[0]):
        k = knot[t]
        f[t] = wts[t, 0] * w[k] + wts[t, 1] * w[k + 1]


@jit
def _walk_grad(steps, sigma, knot, wts, H, g_steps):
    """Back through :func:`_walk`: ``d/d steps`` into ``g_steps`` (K,); returns ``d/d log sigma``."""
    K = steps.shape[0]
    P = np.zeros(K + 1)
    for t in range(H.shape[0]):
        k = knot[t]
        P[k] += wts[t, 0] * H[t]
        P[k + 1] += wts[t, 1] * H[t]
    P[:K] -= P[:K].mean()
    acc, dls = 0.0, 0.0
    for k in range(K - 1, -1, -1):
        acc += P[k]
        g_steps[k] += sigma * acc
        dls += sigma * acc * steps[k]
    return dls


@jit
def log_density(x, data):
    """PyMC's ``model.logp()`` of the envelope model (every constant, scipy's) and its gradient at ``x``.

    Parameters
    ----------
    x : ndarray of shape (n_dim,)
        A point in PyMC's unconstrained coordinates and order (``model.value_vars``).
    data : ndarray
        :func:`user_data`'s packing of the sessions (squared residual norms, cues, the random
        walk's interpolation weights) and of the specification.

    Returns
    -------
    logp : float
    grad : ndarray of shape (n_dim,)
    """
    ns, J, T, K, D = int(data[0]), int(data[1]), int(data[2]), int(data[3]), data[4]
    loglin, has_a, rw = data[5] == 0.0, data[6] != 0.0, data[7] != 0.0
    b_mu, b_sd, n_tot = data[10], data[11], int(data[12])
    n, ia, ib, imu, itau, iraw, ial, isig, ist = _layout(data)
    o = HEADER
    n_d = data[o:o + ns]
    o += ns
    basis = data[o:o + 3 * T].reshape((T, 3)) if rw else data[o:o].reshape((0, 3))
    knot = basis[:, 0].astype(np.int64)
    wts = basis[:, 1:]
    o += 3 * T if rw else 0
    q, cue = data[o:o + n_tot * J * T], data[o + n_tot * J * T:o + 2 * n_tot * J * T]
    g = np.zeros(n)
    lp = 0.0
    alpha = data[9]
    if ial >= 0:
        alpha = 1.0 / (1.0 + math.exp(-x[ial]))
    sigma = math.exp(x[isig]) if rw else 0.0
    tau = math.exp(x[itau]) if itau >= 0 else 0.0
    f, H = np.zeros(T), np.zeros(T)
    d_alpha = 0.0
    row = 0
    for s in range(ns):
        b = x[ib] if ib >= 0 else (x[imu] + tau * x[iraw + s] if imu >= 0 else 0.0)
        d_b = 0.0
        for j in range(J):
            a = x[ia + s * J + j] if has_a else 0.0
            if rw:
                _walk(x[ist + (s * J + j) * K:ist + (s * J + j + 1) * K], sigma, knot, wts, f)
            H[:] = 0.0
            d_a = 0.0
            for dm in range(int(n_d[s])):
                base = ((row + dm) * J + j) * T
                for t in range(T):
                    c = cue[base + t]
                    ls = a + f[t] + (b * c if loglin else 0.5 * math.log1p(-alpha * c))
                    e = q[base + t] * math.exp(-2.0 * ls)
                    lp -= D * ls + 0.5 * e
                    G = e - D
                    d_a += G
                    H[t] += G
                    if loglin:
                        d_b += G * c
                    else:
                        d_alpha -= G * 0.5 * c / (1.0 - alpha * c)
            if has_a:
                g[ia + s * J + j] += d_a
            if rw:
                lo = ist + (s * J + j) * K
                g[isig] += _walk_grad(x[lo:lo + K], sigma, knot, wts, H, g[lo:lo + K])
        row += int(n_d[s])
        if ib >= 0:
            g[ib] += d_b
        elif imu >= 0:
            g[imu] += d_b
            g[iraw + s] += tau * d_b
            g[itau] += tau * d_b * x[iraw + s]
    lp -= 0.5 * D * LOG_2PI * n_tot * J * T
    # priors: a ~ N(0, 1); b ~ N(b_mu, b_sd) or mu_b ~ N(0, 1), tau_b ~ Gamma(2, 10), b_raw ~ N(0, 1);
    # alpha ~ Beta(2, 2) (log-odds); sigma_rw ~ HalfNormal(0.3) (log); steps ~ N(0, 1)
    for lo, m in ((ia, ns * J if has_a else 0), (imu, 1 if imu >= 0 else 0), (iraw, ns if iraw >= 0 else 0),
                  (ist, ns * J * K if rw else 0)):
        for i in range(lo, lo + m):
            lp -= 0.5 * (x[i] * x[i] + LOG_2PI)
            g[i] -= x[i]
    if ib >= 0:
        r = (x[ib] - b_mu) / b_sd
        lp -= 0.5 * (r * r + LOG_2PI) + math.log(b_sd)
        g[ib] -= r / b_sd
    if itau >= 0:
        k, rate = TAU_B
        lp += k * math.log(rate) - math.lgamma(k) + k * x[itau] - rate * tau
        g[itau] += k - rate * tau
    if ial >= 0:
        u = x[ial]
        lp += math.log(6.0) - 2.0 * _softplus(-u) - 2.0 * _softplus(u)
        g[ial] += d_alpha * alpha * (1.0 - alpha) + 2.0 - 4.0 * alpha
    if rw:
        lp += 0.5 * math.log(2.0 / math.pi) - math.log(RW_SD) - 0.5 * (sigma / RW_SD) ** 2 + x[isig]
        g[isig] += 1.0 - (sigma / RW_SD) ** 2
    return lp, g


@jit
def _data_size(head):
    ns, J, T, K, n_tot = int(head[0]), int(head[1]), int(head[2]), int(head[3]), int(head[12])
    return HEADER + ns + (3 * T if head[7] != 0.0 else 0) + 2 * n_tot * J * T


@cfunc(LOGP_SIGNATURE)
def _c_logp(dim, x_, grad_, logp_, data_):
    """nutpie's logp signature (:mod:`cuebench.models.kernels.nutpie_cfunc`)."""
    data = numba.carray(data_, (_data_size(numba.carray(data_, (HEADER,))),))
    n = _layout(data)[0]
    if dim != n:
        return -1
    lp, g = log_density(numba.carray(x_, (n,)), data)
    return deliver(lp, g, numba.carray(grad_, (n,)), logp_)


@jit
def expand_into(x, data, out):
    """The model's variables at ``x`` in :func:`variables` order (constrained; ``b_session`` for several sessions).

    Parameters
    ----------
    x : ndarray of shape (n_dim,)
    data : ndarray
        :func:`user_data`.
    out : ndarray of shape (n_expanded,)
        Written.

    Returns
    -------
    n : int
        Values written.
    """
    ns, J, K = int(data[0]), int(data[1]), int(data[3])
    n, ia, ib, imu, itau, iraw, ial, isig, ist = _layout(data)
    o = 0
    if ia >= 0:
        out[o:o + ns * J] = x[ia:ia + ns * J]
        o += ns * J
    if ib >= 0:
        out[o] = x[ib]
        o += 1
    if imu >= 0:
        tau = math.exp(x[itau])
        out[o], out[o + 1] = x[imu], tau
        out[o + 2:o + 2 + ns] = x[iraw:iraw + ns]
        for s in range(ns):
            out[o + 2 + ns + s] = x[imu] + tau * x[iraw + s]
        o += 2 + 2 * ns
    if ial >= 0:
        out[o] = 1.0 / (1.0 + math.exp(-x[ial]))
        o += 1
    if isig >= 0:
        out[o] = math.exp(x[isig])
        out[o + 1:o + 1 + ns * J * K] = x[ist:ist + ns * J * K]
        o += 1 + ns * J * K
    return o


@cfunc(EXPAND_SIGNATURE)
def _c_expand(dim, n_expanded, x_, out_, data_):
    data = numba.carray(data_, (_data_size(numba.carray(data_, (HEADER,))),))
    n = _layout(data)[0]
    if dim != n:
        return -1
    out = numba.carray(out_, (n_expanded,))
    if expand_into(numba.carray(x_, (n,)), data, out) != n_expanded:
        return -1
    return 0


def supports(spec, sessions) -> bool:
    """Whether :func:`nutpie_model` covers ``spec`` on ``sessions`` (else sample the PyMC model).

    Covered: the random-walk smooth term or none, either link (``"alpha"`` for one session, with
    something to sample), sessions on one grid of frames, time steps and dimensions.

    Parameters
    ----------
    spec : EnvelopeSpec
    sessions : sequence of EnvelopeData

    Returns
    -------
    covered : bool
    """
    if spec.smooth not in ("rw", None) or (spec.link == "alpha" and len(sessions) > 1):
        return False
    if spec.link == "alpha" and spec.alpha is not None and not spec.intercept and spec.smooth is None:
        return False   # nothing to sample
    first = sessions[0]
    return all(s.z.shape[1:] == first.z.shape[1:] and np.array_equal(s.tau, first.tau) for s in sessions)


def user_data(sessions, spec, prior) -> np.ndarray:
    """Pack the sessions' squared residual norms and cues, the random walk's weights and the specification.

    Parameters
    ----------
    sessions : sequence of EnvelopeData
    spec : EnvelopeSpec
        Covered by :func:`supports`.
    prior : CuePrior

    Returns
    -------
    data : ndarray of shape (n_data,), float64
        Header of :data:`HEADER` fields, then demonstrations per session, the interpolation weights
        (T, 3), the squared norms and the cues.
    """
    sessions = list(sessions)
    if not sessions or not supports(spec, sessions):
        raise CuebenchError("envelope kernel: this specification or these sessions are not covered (see supports)")
    _, J, T, D = sessions[0].z.shape
    K = int(spec.n_basis) if spec.smooth == "rw" else 0
    n_d = [s.z.shape[0] for s in sessions]
    head = [len(sessions), J, T, K, D, 0.0 if spec.link == "log-linear" else 1.0, float(spec.intercept),
            float(spec.smooth == "rw"), float(spec.link == "alpha" and spec.alpha is None),
            0.0 if spec.alpha is None else float(spec.alpha), float(prior.b_mu), float(prior.b_sd), sum(n_d), RW_SD]
    basis = _interpolation(rw_basis(sessions[0].tau, K)).ravel() if K else np.zeros(0)
    q = np.concatenate([(s.z ** 2).sum(axis=-1).ravel() for s in sessions])
    cue = np.concatenate([np.asarray(s.cue, float).ravel() for s in sessions])
    return np.ascontiguousarray(np.concatenate([head, n_d, basis, q, cue]), dtype=np.float64)


def _interpolation(phi) -> np.ndarray:
    """The random walk's weights (T, K) as (first knot, its weight, the next knot's weight) per step (T, 3)."""
    T, K = phi.shape
    first = np.argmax(phi != 0.0, axis=1)
    padded = np.concatenate([phi, np.zeros((T, 1))], axis=1)
    rows = np.arange(T)
    out = np.stack([first, padded[rows, first], padded[rows, first + 1]], axis=1).astype(float)
    rebuilt = np.zeros((T, K + 1))
    rebuilt[rows, first], rebuilt[rows, first + 1] = out[:, 1], out[:, 2]
    if not np.array_equal(rebuilt[:, :K], phi) or np.any(rebuilt[:, K]):
        raise CuebenchError("envelope kernel: the random walk's basis is not a linear interpolation between knots")
    return out


def variables(sessions, spec) -> list[tuple[str, tuple, tuple]]:
    """The variables the sampler records, as the PyMC model names them.

    Parameters
    ----------
    sessions : sequence of EnvelopeData
    spec : EnvelopeSpec

    Returns
    -------
    variables : list of (str, tuple, tuple)
        ``(name, shape, dims)`` per variable.
    """
    ns, J = len(sessions), sessions[0].z.shape[1]
    multi = ns > 1
    out = []
    if spec.intercept:
        out.append(("a", (ns, J) if multi else (J,), ("session", "frame") if multi else ("frame",)))
    if spec.link == "log-linear":
        if multi:
            out += [("mu_b", (), ()), ("tau_b", (), ()), ("b_raw", (ns,), ("session",)),
                    ("b_session", (ns,), ("session",))]
        else:
            out.append(("b", (), ()))
    elif spec.alpha is None:
        out.append(("alpha", (), ()))
    if spec.smooth == "rw":
        K = int(spec.n_basis)
        out += [("sigma_rw", (), ()), ("steps", (ns, J, K) if multi else (J, K),
                                       ("session", "frame", "basis") if multi else ("frame", "basis"))]
    return out


def nutpie_model(sessions, spec, prior):
    """A nutpie model of the envelope model on ``sessions`` (no compile: the functions above).

    Chains start at ``uniform(-1, 1)`` in every unconstrained coordinate (as PyMC's jitter), from
    the seed nutpie passes per chain.

    Parameters
    ----------
    sessions : sequence of EnvelopeData
    spec : EnvelopeSpec
    prior : CuePrior

    Returns
    -------
    model : nutpie.compile_pymc.CompiledPyMCModel
    """
    sessions = list(sessions)
    data = user_data(sessions, spec, prior)
    n = int(_layout(data)[0])
    var = variables(sessions, spec)
    sizes = [int(np.prod(shape)) for _, shape, _ in var]
    ends = np.cumsum(sizes)
    ns, J = len(sessions), sessions[0].z.shape[1]
    coords = {"frame": np.arange(J), "session": np.arange(ns), "basis": np.arange(int(spec.n_basis))}

    def initial_point(seed):
        return np.random.default_rng(seed).uniform(-1.0, 1.0, n)

    return compat.nutpie_compiled_model(
        _n_dim=n, dims={name: dims for name, _, dims in var if dims}, _coords=coords,
        _shapes={name: shape for name, shape, _ in var}, compiled_logp_func=_c_logp, compiled_expand_func=_c_expand,
        initial_point_func=initial_point, shared_data={}, user_data=data, n_expanded=int(ends[-1]),
        shape_info=([v[0] for v in var], [slice(int(e - s), int(e)) for e, s in zip(ends, sizes)],
                    [v[1] for v in var]),
        logp_func=None, expand_func=None)


def log_density_of(x, sessions, spec, prior):
    """:func:`log_density` at ``x`` (PyMC's coordinate order) for ``sessions``.

    Parameters
    ----------
    x : array-like of shape (n_dim,)
    sessions : sequence of EnvelopeData
    spec : EnvelopeSpec
    prior : CuePrior

    Returns
    -------
    logp : float
    grad : ndarray of shape (n_dim,)
    """
    data = user_data(list(sessions), spec, prior)
    x = np.ascontiguousarray(x, dtype=np.float64)
    n = int(_layout(data)[0])
    if x.shape != (n,):
        raise CuebenchError(f"point: expected {n} coordinates, got shape {x.shape}")
    return log_density(x, data)


def expand(x, sessions, spec, prior) -> dict:
    """The recorded variables at ``x``, by name (for tests).

    Parameters
    ----------
    x : array-like of shape (n_dim,)
    sessions : sequence of EnvelopeData
    spec : EnvelopeSpec
    prior : CuePrior

    Returns
    -------
    variables : dict of {str: ndarray}
        Shapes as :func:`variables` gives them.
    """
    sessions = list(sessions)
    data = user_data(sessions, spec, prior)
    var = variables(sessions, spec)
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.shape != (int(_layout(data)[0]),):
        raise CuebenchError(f"point: expected {int(_layout(data)[0])} coordinates, got shape {x.shape}")
    out = np.empty(sum(int(np.prod(s)) for _, s, _ in var))
    expand_into(x, data, out)
    res, o = {}, 0
    for name, shape, _ in var:
        m = int(np.prod(shape))
        res[name] = out[o:o + m].reshape(shape)
        o += m
    return res


__all__ = ["log_density", "log_density_of", "nutpie_model", "supports", "user_data", "variables", "expand"]

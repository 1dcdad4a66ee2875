"""Compiled inner loops of the streaming speech detector (Table III online phase, Eq. 2).

Frame normalisation (:func:`normalise_frames`), the windowed scaled forward procedure of both HMMs
with block prefix and suffix products (:func:`score_frames`; van Herk, Pattern Recogn. Lett. 13,
1992; Gil & Werman, IEEE TPAMI 15(5), 1993) and both together (:func:`push_frames`), one numba call
per chunk for :class:`cuebench.models.cues.prosody.StreamingDetector`. The state lives in arrays owned by
the caller; numba compiles on the first call.
"""
from __future__ import annotations

import math

import numpy as np

from .jit import LazyKernels

TINY = 1e-300            # a zero sum only if every path underflowed: log stays finite
_kernel = LazyKernels(globals())   # the kernels below, compiled together on first use


@_kernel
def normalise_frames(f0, energy, voiced, reference, speaker, prior, run, out):
    """Normalise raw frames in one compiled pass.

    Parameters
    ----------
    f0, energy : ndarray of shape (c,)
        Pitch (Hz, 0 = unvoiced) and energy (dB) of the new frames.
    voiced : ndarray of shape (c,), bool
        Voicing (``f0 > 0``): only voiced frames update the running estimate; unvoiced ones get NaN pitch.
    reference : ndarray of shape (4,) or (0,)
        Speaker reference (pitch_st, pitch_scale, energy_db, energy_scale), or empty for the running estimate.
    speaker : bool
        Running estimate divides by the running spreads (speaker normalisation), else only subtracts means.
    prior : ndarray of shape (3,)
        ``PRIOR_FRAMES * prior_scale**2`` of pitch and energy, and ``PRIOR_FRAMES``.
    run : ndarray of shape (5,)
        Voiced count, sums and sums of squares of (semitone, dB) so far; updated in place.
    out : ndarray of shape (c, 2)
        Receives the observations (NaN pitch where unvoiced).
    """
    use_ref = reference.size == 4
    for t in range(f0.size):
        v = voiced[t]
        st = 12.0 * math.log2(f0[t]) if v else 0.0
        if use_ref:
            out[t, 0] = (st - reference[0]) / reference[1]
            out[t, 1] = (energy[t] - reference[2]) / reference[3]
        else:
            if v:
                run[0] += 1.0
                run[1] += st
                run[2] += energy[t]
                run[3] += st * st
                run[4] += energy[t] * energy[t]
            nv = run[0]
            n = max(nv, 1.0)
            m0, m1 = run[1] / n, run[2] / n
            o0, o1 = st - m0, energy[t] - m1
            if speaker:
                v0 = max(run[3] / n - m0 * m0, 0.0) * nv
                v1 = max(run[4] / n - m1 * m1, 0.0) * nv
                o0 /= math.sqrt((v0 + prior[0]) / (nv + prior[2]))
                o1 /= math.sqrt((v1 + prior[1]) / (nv + prior[2]))
            out[t, 0], out[t, 1] = o0, o1
        if not v:
            out[t, 0] = np.nan



@_kernel
def mul_normalised(X, Y, P):
    """``P = X @ Y`` (square matrices) renormalised to sum 1.

    Parameters
    ----------
    X, Y : ndarray of shape (k1, k1)
    P : ndarray of shape (k1, k1)
        Written.

    Returns
    -------
    log_scale : float
        Log of the factor removed (at least ``log TINY``).
    """
    k1 = X.shape[0]
    total = 0.0
    for i in range(k1):
        for j in range(k1):
            acc = 0.0
            for r in range(k1):
                acc += X[i, r] * Y[r, j]
            P[i, j] = acc
            total += acc
    total = max(total, TINY)
    for i in range(k1):
        for j in range(k1):
            P[i, j] /= total
    return math.log(total)


@_kernel
def copy_into(src, dst):
    """``dst[:] = src`` for square matrices (an explicit loop compiles faster than a slice assignment).

    Parameters
    ----------
    src : ndarray of shape (k1, k1)
    dst : ndarray of shape (k1, k1)
        Written.
    """
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@_kernel
def set_identity(M):
    """Set a square matrix to the identity, in place.

    Parameters
    ----------
    M : ndarray of shape (k1, k1)
    """
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            M[i, j] = 1.0 if i == j else 0.0


@_kernel
def close_block(block, block_s, block_v, suffix, suffix_s, work, tmp):
    """Suffix products (row 0, voiced frames only) of a completed block, for the windows of the next.

    Parameters
    ----------
    block : ndarray of shape (B, 2, K + 1, K + 1)
    block_s : ndarray of shape (B, 2)
    block_v : ndarray of shape (B,), bool
        The block's scaled matrices, log scales and voicing.
    suffix : ndarray of shape (B, 2, K + 1)
    suffix_s : ndarray of shape (B, 2)
        Written: row 0 of each suffix product and its log scale.
    work, tmp : ndarray of shape (2, K + 1, K + 1)
        Work space.
    """
    B, k1 = block_v.size, work.shape[1]
    for h in range(2):
        ss = 0.0
        set_identity(work[h])
        for r in range(B - 1, -1, -1):
            if block_v[r]:
                ss += block_s[r, h] + mul_normalised(block[r, h], work[h], tmp[h])
                copy_into(tmp[h], work[h])
            for i in range(k1):
                suffix[r, h, i] = work[h, 0, i]
            suffix_s[r, h] = ss


@_kernel
def score_frames(obs, voiced, model, A_aug, ints, block, block_s, block_v, prefix, prefix_s,
                  suffix, suffix_s, ring, out_p, out_ll):
    """Score new frames in one compiled pass: window log-likelihoods and p^S.

    Every state array is updated in place.

    Parameters
    ----------
    obs : ndarray of shape (c, 2)
        Normalised frames (ignored where masked).
    voiced : ndarray of shape (c,), bool
        Mask; masked frames are identities in the forward procedure.
    model : ndarray of shape (1 + 2K, 6)
        Row 0: (min_voiced, silent_p, a, b, 0, 0); row 1 + hK + k: (mean 0, mean 1, L00, L10, L11, log det)
        of state k of model h (0 attentional, 1 neutral).
    A_aug : ndarray of shape (2, K + 1, K + 1)
        Augmented transition matrices (row 0: the start state, pi).
    ints : ndarray of shape (3,), int64
        Frames scored, whether a previous block's suffixes exist, voiced frames in the current window.
    block, block_s, block_v : ndarray of shape (B, 2, K + 1, K + 1), (B, 2), (B,)
        Scaled matrices, log scales and voicing of the current block so far.
    prefix, prefix_s : ndarray of shape (2, K + 1, K + 1), (2,)
        Product of the current block's matrices so far and its log scale.
    suffix, suffix_s : ndarray of shape (B, 2, K + 1), (B, 2)
        Row 0 of the previous block's suffix products and their log scales.
    ring : ndarray of shape (B,), int64
        Voicing of the last B frames (by block position).
    out_p, out_ll : ndarray of shape (c,), (c, 2)
        Receive p^S and the window log-likelihoods (log L^A, log L^N).
    """
    B, k1 = block_v.size, A_aug.shape[1]
    K = k1 - 1
    log_2pi = math.log(2.0 * math.pi)
    min_voiced, silent_p, a, b = model[0, 0], model[0, 1], model[0, 2], model[0, 3]
    emit = np.empty((2, k1))
    tmp = np.empty((2, k1, k1))
    work = np.empty((2, k1, k1))
    for t in range(obs.shape[0]):
        n, has_prev, count = ints[0], ints[1], ints[2]
        q = n % B
        v = voiced[t]
        block_v[q] = v
        for h in range(2):
            if v:
                # log N(y; mu_hk, Sigma_hk) through the 2x2 Cholesky factor (L00, L10, L11, log det)
                mx = -math.inf
                for k in range(K):
                    p = model[1 + h * K + k]
                    z0 = (obs[t, 0] - p[0]) / p[2]
                    z1 = (obs[t, 1] - p[1] - p[3] * z0) / p[4]
                    emit[h, k + 1] = -0.5 * (z0 * z0 + z1 * z1 + p[5] + 2.0 * log_2pi)
                    mx = max(mx, emit[h, k + 1])
                for i in range(k1):
                    block[q, h, i, 0] = 0.0       # nothing ever returns to the start state
                    for k in range(1, k1):
                        block[q, h, i, k] = A_aug[h, i, k] * math.exp(emit[h, k] - mx)
                block_s[q, h] = mx
                prefix_s[h] += mx + mul_normalised(prefix[h], block[q, h], tmp[h])
                copy_into(tmp[h], prefix[h])
            # the window ending here: previous block's suffix from q + 1 times this block's prefix to q
            if has_prev == 1 and q < B - 1:
                acc = 0.0
                for i in range(k1):
                    col = 0.0
                    for j in range(1, k1):
                        col += prefix[h, i, j]
                    acc += suffix[q + 1, h, i] * col
                out_ll[t, h] = suffix_s[q + 1, h] + prefix_s[h] + math.log(max(acc, TINY))
            else:
                col = 0.0
                for j in range(1, k1):
                    col += prefix[h, 0, j]
                out_ll[t, h] = prefix_s[h] + math.log(max(col, TINY))
        if n >= B:
            count -= ring[q]
        ring[q] = 1 if v else 0
        count += ring[q]
        if count >= min_voiced:
            out_p[t] = 1.0 / (1.0 + math.exp(-(a * (out_ll[t, 0] - out_ll[t, 1]) + b)))
        else:
            out_p[t] = silent_p
        if q == B - 1:
            close_block(block, block_s, block_v, suffix, suffix_s, work, tmp)
            has_prev = 1
            for h in range(2):
                prefix_s[h] = 0.0
                set_identity(prefix[h])
        ints[0], ints[1], ints[2] = n + 1, has_prev, count


@_kernel
def push_frames(f0, energy, reference, speaker, prior, run, model, A_aug, ints, block, block_s, block_v,
                prefix, prefix_s, suffix, suffix_s, ring, t0, step, out_obs, out_p, out_ll, out_t):
    """Raw frames to p^S in one compiled call: :func:`normalise_frames` then :func:`score_frames`.

    Checks first that every pitch and energy value is finite; voicing is ``f0 > 0``.

    Parameters
    ----------
    f0, energy : ndarray of shape (c,)
    reference, speaker, prior, run :
        As in :func:`normalise_frames`.
    model, A_aug, ints, block, block_s, block_v, prefix, prefix_s, suffix, suffix_s, ring :
        As in :func:`score_frames`.
    t0, step : float
        The frame grid: frame ``k`` is at ``t0 + step * k``.
    out_obs : ndarray of shape (c, 2)
    out_p : ndarray of shape (c,)
    out_ll : ndarray of shape (c, 2)
    out_t : ndarray of shape (c,)
        Written: observations, p^S, window log-likelihoods and frame times.

    Returns
    -------
    ok : bool
        False (state untouched) if a pitch or energy value is not finite.
    """
    c = f0.size
    for t in range(c):
        if not (math.isfinite(f0[t]) and math.isfinite(energy[t])):
            return False
    voiced = np.empty(c, dtype=np.bool_)
    for t in range(c):
        voiced[t] = f0[t] > 0.0
        out_t[t] = t0 + step * float(ints[0] + t)
    normalise_frames(f0, energy, voiced, reference, speaker, prior, run, out_obs)
    score_frames(out_obs, voiced, model, A_aug, ints, block, block_s, block_v, prefix, prefix_s,
                 suffix, suffix_s, ring, out_p, out_ll)
    return True

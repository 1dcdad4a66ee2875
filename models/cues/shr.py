"""Sun's subharmonic-to-harmonic ratio (SHR) pitch tracker, vectorized over frames.

The paper's f0 extractor (Table III), written from Sun, "Pitch determination and voice quality
analysis using subharmonic-to-harmonic ratio", ICASSP 2002: 40 ms Hamming frames every 10 ms, the
log-frequency spectrum's alternating shift-and-sum, the 0.4 SHR threshold between the harmonic and
the subharmonic peak. Added: parabolic peak refinement and an energy and autocorrelation voicing
gate (Boersma, IFA Proceedings 17, 1993).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import sparse

from ..common.checks import as_float_array
from ..common.errors import CuebenchError
from ..kernels.jit import njit_cached


@dataclass(frozen=True)
class ShrResult:
    """Output of :func:`shr_pitch`.

    Parameters
    ----------
    times : ndarray of shape (m,)
        Frame centres in seconds.
    f0 : ndarray of shape (m,)
        Fundamental frequency in Hz; 0 where the frame is unvoiced.
    shr : ndarray of shape (m,)
        Subharmonic-to-harmonic ratio of each frame (0 when only one peak).
    voiced : ndarray of shape (m,), bool
    """
    times: np.ndarray
    f0: np.ndarray
    shr: np.ndarray
    voiced: np.ndarray


@lru_cache(maxsize=8)
def _design(sr: int, seg: int, f0_min: float, f0_max: float, ceiling: float):
    """Matrices shared by all frames: FFT size, log-axis interpolation and shift-sum."""
    fftlen = 1
    while fftlen < seg * 1.5:  # Sun's interpolation depth of 0.5
        fftlen *= 2
    freq = sr * np.arange(1, fftlen // 2 + 1) / fftlen  # bin k >= 1 (no DC: log axis)
    limit = int(np.searchsorted(freq, ceiling))  # first bin at or above the ceiling
    limit = min(limit, freq.size - 1)
    freq = freq[: limit + 1]
    logf = np.log2(freq)
    min_bin = logf[-1] - logf[-2]
    interp_logf = np.arange(logf[0], logf[-1] + 1e-12, min_bin)
    n_interp = interp_logf.size
    # linear interpolation of the FFT bins onto the log axis, as a sparse matrix
    j = np.clip(np.searchsorted(logf, interp_logf, side="right") - 1, 0, logf.size - 2)
    w = (interp_logf - logf[j]) / (logf[j + 1] - logf[j])
    rows = np.concatenate([np.arange(n_interp)] * 2)
    cols = np.concatenate([j, j + 1]) + 1  # +1: spectrum column 0 is DC
    vals = np.concatenate([1.0 - w, w])
    interp = sparse.csr_matrix((vals, (rows, cols)), shape=(n_interp, limit + 2))
    # shift-and-sum: D[p] = sum_i sign_i a[p + s_i], s_i = round(log2(i)/min_bin)
    n_shift = int(ceiling // f0_min)
    n_shift = (n_shift - n_shift % 2) * 4
    i = np.arange(1, n_shift + 1)
    s = np.rint(np.log2(i) / min_bin).astype(int)
    sign = np.where(i % 2 == 0, 1.0, -1.0)
    r_list, c_list, v_list = [], [], []
    p = np.arange(n_interp)
    for si, sg in zip(s, sign):  # design time only (<= 100 shifts), not per frame
        keep = p + si < n_interp
        r_list.append(p[keep]); c_list.append(p[keep] + si); v_list.append(np.full(keep.sum(), sg))
    shift = sparse.csr_matrix((np.concatenate(v_list), (np.concatenate(r_list), np.concatenate(c_list))),
                              shape=(n_interp, n_interp))
    shift.sum_duplicates()
    lower = int(np.argmax(interp_logf >= np.log2(f0_min / 2)))
    upper = int(np.argmax(interp_logf >= np.log2(f0_max / 2))) if interp_logf[-1] >= np.log2(f0_max / 2) \
        else n_interp - 1
    return fftlen, limit, interp, shift, interp_logf, min_bin, lower, upper


def shr_pitch(x, sr: int, f0_min: float = 50.0, f0_max: float = 500.0, frame_length: float = 0.040,
              step: float = 0.010, ceiling: float = 1250.0, threshold: float = 0.4,
              silence_db: float = 40.0, voicing_threshold: float = 0.45) -> ShrResult:
    """Pitch of a mono signal by Sun's SHR algorithm.

    Parameters
    ----------
    x : array_like of shape (n,)
        Samples (any scale).
    sr : int
        Sampling rate in Hz; must exceed ``2 * ceiling``.
    f0_min, f0_max : float
        Search range in Hz (Sun's default 50-500).
    frame_length, step : float
        Frame length and hop in seconds (40 ms, 10 ms).
    ceiling : float
        Highest frequency of the spectrum used, Hz.
    threshold : float
        SHR threshold choosing the subharmonic (0.4).
    silence_db, voicing_threshold : float
        Extra voicing gates (module docstring); ``voicing_threshold=0`` and
        ``silence_db=inf`` keep Sun's rule alone.

    Returns
    -------
    ShrResult
        Frame ``k`` covers samples ``[k * hop, k * hop + seg)`` and is centred
        at ``(k * hop + seg / 2) / sr``.
    """
    x = as_float_array(x, "signal", ndim=1)
    if sr <= 2 * ceiling:
        raise CuebenchError(f"sampling rate {sr} Hz too low for a {ceiling} Hz spectrum ceiling")
    if not 0 < f0_min < f0_max:
        raise CuebenchError(f"need 0 < f0_min < f0_max, got {f0_min}, {f0_max}")
    seg = int(round(frame_length * sr))
    hop = int(round(step * sr))
    if x.size < seg:
        raise CuebenchError(f"signal too short for one {frame_length * 1e3:.0f} ms frame ({x.size} samples)")
    fftlen, limit, interp, shift, interp_logf, min_bin, lower, upper = _design(
        int(sr), seg, float(f0_min), float(f0_max), float(ceiling))
    frames = np.lib.stride_tricks.sliding_window_view(x, seg)[::hop]  # (m, seg) view
    m = frames.shape[0]
    frames = frames - frames.mean(axis=1, keepdims=True)
    # Extra voicing gate on energy first: a frame 40 dB below the loudest is unvoiced whatever its
    # spectrum, so Sun's rule runs on the other frames alone (each frame's numbers are its own; about
    # half of a narration is silence).
    e_db = 10 * np.log10(np.sum(frames ** 2, axis=1) + 1e-20)
    loud = np.flatnonzero(e_db > e_db.max() - silence_db)
    f0, shr, voiced = np.zeros(m), np.zeros(m), np.zeros(m, bool)
    f0[loud], shr[loud], voiced[loud] = _sun_rule(frames[loud], fftlen, limit, interp, shift, interp_logf,
                                                  min_bin, lower, upper, threshold, f0_max)
    if voicing_threshold > 0:   # and the periodicity gate where the others left a frame voiced
        rows = np.flatnonzero(voiced)
        voiced[rows] = _periodicity(frames[rows], sr / f0[rows]) >= voicing_threshold
    f0, shr = np.where(voiced, f0, 0.0), np.where(voiced, shr, 0.0)
    times = (np.arange(m) * hop + seg / 2) / sr
    return ShrResult(times=times, f0=f0, shr=shr, voiced=voiced)


def _sun_rule(frames, fftlen, limit, interp, shift, interp_logf, min_bin, lower, upper, threshold, f0_max):
    """Sun's SHR rule on frames (k, seg): (f0 in Hz, SHR, voiced by a positive peak), each of shape (k,)."""
    spec = np.abs(np.fft.rfft(frames * np.hamming(frames.shape[1]), fftlen, axis=1))  # (k, fftlen/2+1)
    amp = (interp @ spec[:, : limit + 2].T).T  # (k, L) on the log axis
    amp -= amp.min(axis=1, keepdims=True)
    diff = (shift @ amp.T).T  # (k, L) even minus odd shifted sums
    peak, idx1, mag1, shr = _choose_peak(diff, lower, upper, min_bin, threshold)
    return _refined_f0(diff, peak, interp_logf, min_bin, f0_max), shr, mag1 > 0


def _choose_peak(diff, lower: int, upper: int, min_bin: float, threshold: float):
    """Sun's choice per frame: the highest peak, or the one an octave above when the SHR is small.

    Returns (chosen peak index, highest peak index, its magnitude, SHR), each of shape (m,).
    """
    m, L = diff.shape
    search = diff[:, lower: upper + 1]
    idx1 = lower + np.argmax(search, axis=1)
    mag1 = diff[np.arange(m), idx1]
    # second peak one octave above, inside the search region
    top = min(L - 1, upper)
    start = idx1 + int(round(np.log2(2 - 0.0625) / min_bin))
    stop = np.minimum(idx1 + int(round(np.log2(2 + 0.0625) / min_bin)), top)
    cols = np.arange(L)[None, :]
    window = (cols >= start[:, None]) & (cols <= stop[:, None])
    has_window = start <= top
    masked = np.where(window, diff, -np.inf)
    idx2 = np.argmax(masked, axis=1)
    mag2 = np.where(has_window, masked[np.arange(m), idx2], -np.inf)
    two = has_window & (mag2 > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        shr = np.where(two, (mag1 - mag2) / (mag1 + mag2), 0.0)
    peak = np.where(two & (shr <= threshold), idx2, idx1)
    return peak, idx1, mag1, shr


def _refined_f0(diff, peak, interp_logf, min_bin: float, f0_max: float) -> np.ndarray:
    """f0 (Hz) of the chosen peaks, refined by a parabola on the log-frequency axis."""
    m, L = diff.shape
    pc = np.clip(peak, 1, L - 2)
    y0, y1, y2 = diff[np.arange(m), pc - 1], diff[np.arange(m), pc], diff[np.arange(m), pc + 1]
    den = y0 - 2 * y1 + y2
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where((den < 0) & (pc == peak), 0.5 * (y0 - y2) / den, 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    f0 = 2.0 * 2.0 ** (interp_logf[pc] + delta * min_bin)
    return np.where(f0 > f0_max, f0 / 2, f0)


def _periodicity(frames: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """Window-corrected normalised autocorrelation of each frame at a fractional lag (samples).

    Boersma's ``r(k) / r(0)`` of the Hann-windowed frame divided by the window's own, at the four
    whole lags around the estimate (the peak may sit a sample away from it) and linearly
    interpolated at the estimate; the best of these. The autocorrelation is summed directly at
    those lags (:func:`_lag_products`): only five of its values are read, which a full FFT of each
    frame (equal to rounding, :func:`_periodicity_fft`) computes at several times the cost.
    """
    m, seg = frames.shape
    win = _hann_inner(seg)
    lag = np.clip(lag, 1, seg - 2)
    lo = np.floor(lag).astype(np.int64)
    frac = lag - lo
    lags = np.clip(lo[:, None] + np.arange(-1, 3), 0, seg - 1)          # (m, 4): lo-1 .. lo+2
    r = np.empty((m, 5))
    _lag_products(np.ascontiguousarray(frames * win), np.ascontiguousarray(lags), r)
    rw = _window_autocorrelation(seg)
    with np.errstate(invalid="ignore", divide="ignore"):
        rn = np.nan_to_num((r[:, 1:] / r[:, :1]) / (rw[lags] / rw[0]))
    interp = (1 - frac) * rn[:, 1] + frac * rn[:, 2]
    return np.maximum(interp, rn.max(axis=1))


def _periodicity_fft(frames: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """:func:`_periodicity` through the whole autocorrelation by FFT (the reference it is tested against)."""
    m, seg = frames.shape
    win = _hann_inner(seg)
    nfft = 1 << int(np.ceil(np.log2(2 * seg)))
    r = np.fft.irfft(np.abs(np.fft.rfft(frames * win, nfft, axis=1)) ** 2, nfft, axis=1)[:, :seg]
    rw = np.fft.irfft(np.abs(np.fft.rfft(win, nfft)) ** 2, nfft)[:seg]
    with np.errstate(invalid="ignore", divide="ignore"):
        rn = (r / r[:, :1]) / (rw / rw[0])
    rn = np.nan_to_num(rn)
    lag = np.clip(lag, 1, seg - 2)
    lo = np.floor(lag).astype(int)
    frac = lag - lo
    rows = np.arange(m)
    cand = np.stack([rn[rows, np.clip(lo + d, 0, seg - 1)] for d in (-1, 0, 1, 2)], axis=1)
    interp = (1 - frac) * rn[rows, lo] + frac * rn[rows, lo + 1]
    return np.maximum(interp, cand.max(axis=1))


def _hann_inner(seg: int) -> np.ndarray:
    """The Hann window of ``seg`` samples without its zero end points."""
    return np.hanning(seg + 2)[1:-1]


@lru_cache(maxsize=8)
def _window_autocorrelation(seg: int) -> np.ndarray:
    """``sum_n w(n) w(n + k)`` of :func:`_hann_inner` for k = 0..seg-1 (read-only)."""
    w = _hann_inner(seg)
    rw = np.correlate(w, w, mode="full")[seg - 1:]
    rw.flags.writeable = False
    return rw


def _lag_products(y: np.ndarray, lags: np.ndarray, out: np.ndarray) -> None:
    """``out[i] = (r_i(0), r_i(lags[i, 0]), ...)`` with ``r_i(k) = sum_n y[i, n] y[i, n + k]``: y (m, seg),
    lags (m, j) whole lags in 0..seg-1, out (m, j + 1). Compiled on first use (numba, cached on disk)."""
    global _lag_products
    _lag_products = njit_cached(_lag_products_py)
    _lag_products(y, lags, out)


def _lag_products_py(y, lags, out):
    m, seg = y.shape
    for i in range(m):
        s = 0.0
        for n in range(seg):
            s += y[i, n] * y[i, n]
        out[i, 0] = s
        for j in range(lags.shape[1]):
            k = lags[i, j]
            s = 0.0
            for n in range(seg - k):
                s += y[i, n] * y[i, n + k]
            out[i, j + 1] = s



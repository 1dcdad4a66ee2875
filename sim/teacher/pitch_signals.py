"""Synthetic voiced signals of known f0, and the gross pitch error (for Table III's pitch trackers).

Two sources with a speech-like f0 contour (:func:`contour`: a glide, a rise-fall and vibrato):

* :func:`harmonic` -- a sum of harmonics (1/k amplitudes, random phases) below 7 kHz;
* :func:`glottal` -- Rosenberg glottal pulses through lip radiation and three formants
  (600, 1400, 2600 Hz), closer to a voice: the fundamental is weak against the formants;

both with white noise at a given SNR, at 16 kHz. :func:`gross_error` scores a pitch track
against the known contour: a frame is a gross error when its f0 is more than 20 % off
(the usual definition; octave errors are gross errors), counted over frames the tracker calls
voiced; voicing recall is the fraction of frames it calls voiced.
"""
from __future__ import annotations

import numpy as np
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.errors import CuebenchError
from scipy.signal import lfilter

SR = 16000


def contour(t, base: float) -> np.ndarray:
    """A speech-like f0 contour (Hz) around ``base`` at times ``t`` (s), shape (n,)."""
    t = as_float_array(t, "t", ndim=1, min_rows=2)
    if not base > 0:
        raise CuebenchError(f"base: f0 must be positive, got {base}")
    return base * (1 + 0.25 * np.sin(2 * np.pi * 0.6 * t) + 0.15 * t / t[-1] + 0.02 * np.sin(2 * np.pi * 5 * t))


def _check_f0(f0):
    f0 = as_float_array(f0, "f0", ndim=1, min_rows=2)
    if np.any(f0 <= 0) or np.any(f0 >= SR / 2):
        raise CuebenchError(f"f0: must lie in (0, {SR // 2}) Hz")
    return f0


def _noisy(x, snr_db, rng):
    if not np.isfinite(snr_db):
        raise CuebenchError(f"snr_db: must be finite, got {snr_db}")
    x = x / np.abs(x).max() * 0.5
    return x + rng.normal(0, x.std() * 10 ** (-snr_db / 20), x.size)


def harmonic(f0, snr_db: float, rng) -> np.ndarray:
    """Sum of harmonics of the per-sample f0 (n,) below 7 kHz, plus white noise at ``snr_db``; shape (n,)."""
    f0 = _check_f0(f0)
    rng = np.random.default_rng(rng)
    phase = 2 * np.pi * np.cumsum(f0) / SR
    k = np.arange(1, int(7000 / f0.min()) + 1)
    alive = k[:, None] * f0[None, :] < 7000  # no aliasing when f0 rises
    x = (np.sin(k[:, None] * phase[None, :] + rng.uniform(0, 2 * np.pi, (k.size, 1))) / k[:, None] * alive).sum(0)
    return _noisy(x, snr_db, rng)


def glottal(f0, snr_db: float, rng) -> np.ndarray:
    """Rosenberg glottal pulses (open 40 %, closing 16 %), lip radiation, three formants, white noise; (n,)."""
    f0 = _check_f0(f0)
    rng = np.random.default_rng(rng)
    u = np.mod(np.cumsum(f0) / SR, 1.0)
    tp, tn = 0.40, 0.16
    g = np.where(u < tp, 0.5 * (1 - np.cos(np.pi * u / tp)),
                 np.where(u < tp + tn, np.cos(np.pi * (u - tp) / (2 * tn)), 0.0))
    x = np.diff(g, prepend=0.0)
    for fc, bw in ((600, 80), (1400, 100), (2600, 150)):
        r = np.exp(-np.pi * bw / SR)
        x = lfilter([1 - r], [1, -2 * r * np.cos(2 * np.pi * fc / SR), r * r], x)
    return _noisy(x, snr_db, rng)


def gross_error(t_est, f0_est, t_true, f0_true, tolerance: float = 0.2) -> tuple[float, float]:
    """Gross pitch error rate and voicing recall of a pitch track against the known contour.

    Parameters
    ----------
    t_est, f0_est : ndarray of shape (m,)
        The tracker's frame times (s) and f0 (Hz, 0 = unvoiced).
    t_true, f0_true : ndarray of shape (n,)
        The true contour (increasing times).
    tolerance : float
        Relative error above which a voiced frame is a gross error (0.2 = 20 %).

    Returns
    -------
    gpe : float
        Fraction of frames inside the signal called voiced whose f0 is off by more than
        ``tolerance`` (1.0 when no frame is voiced).
    recall : float
        Fraction of the frames inside the signal called voiced (the signal is voiced throughout).
    """
    t_est = as_float_array(t_est, "t_est", ndim=1)
    f0_est = as_float_array(f0_est, "f0_est", shape=(t_est.size,))
    t_true = as_float_array(t_true, "t_true", ndim=1, min_rows=2)
    f0_true = as_float_array(f0_true, "f0_true", shape=(t_true.size,))
    ref = np.interp(t_est, t_true, f0_true)
    inside = (t_est >= t_true[0]) & (t_est <= t_true[-1])
    if not inside.any():
        raise CuebenchError("t_est: no frame inside the signal")
    v = (f0_est > 0) & inside
    gpe = float(np.mean(np.abs(f0_est[v] - ref[v]) > tolerance * ref[v])) if v.any() else 1.0
    return gpe, float(v.sum() / inside.sum())

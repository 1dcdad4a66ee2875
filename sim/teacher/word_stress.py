"""Word-level stress: one word of a recorded sentence emphasised by PSOLA, and frame labels from its time.

:func:`emphasise_word` raises the pitch, lengthens and amplifies the stretch of a
recording that holds the word (Praat ``Manipulation``, overlap-add, as
:func:`cuebench.sim.teacher.real_corpus.resynthesize`), the rest untouched, and
returns where the word lies in the result; :func:`stress_labels` turns that time
into the frames where a detector of window W should fire and those where it should not.
"""
from __future__ import annotations

import numpy as np
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher.real_corpus import PITCH_CEILING, PITCH_FLOOR


def emphasise_word(x, sr, median_f0: float, start: float, end: float, shift_st: float = 4.0,
                   slower: float = 0.3, gain_db: float = 6.0, ramp: float = 0.02,
                   praat_seed: int = 0) -> tuple[np.ndarray, tuple[float, float]]:
    """Word-level stress: PSOLA emphasis of the stretch ``[start, end]`` (s) of a recording, the rest untouched.

    Within the stretch the pitch is raised by ``shift_st`` semitones, the duration stretched by
    ``1 + slower`` and the level raised by ``gain_db``, each faded in and out over ``ramp``
    seconds beyond its edges (so the manipulation has no step).

    Parameters
    ----------
    x : ndarray of shape (n,)
    sr : int
    median_f0 : float
        The speaker's median f0 (Hz), which the neutral parts keep (checked positive).
    start, end : float
        The word's time in ``x``; ``ramp <= start < end <= duration - ramp``.
    shift_st, slower, gain_db : float
        Pitch raise (semitones), relative lengthening (> -1), amplification (dB).
    ramp : float
    praat_seed : int
        As in :func:`cuebench.sim.teacher.real_corpus.resynthesize`.

    Returns
    -------
    y : ndarray of shape (m,)
        At ``sr``; ``m / sr`` is about the input duration plus ``(end - start + ramp) * slower``.
    interval : (float, float)
        The word's time in ``y``.
    """
    import parselmouth
    from parselmouth.praat import call, run

    dur = len(x) / sr
    if not (np.isfinite(median_f0) and median_f0 > 0 and slower > -1 and ramp > 0):
        raise CuebenchError("emphasise_word: need a positive median f0 and ramp, slower > -1")
    if not (ramp <= start < end <= dur - ramp):
        raise CuebenchError(f"emphasise_word: word [{start}, {end}] s must lie within the {dur:.2f} s recording, "
                            f"{ramp} s from its ends")
    snd = parselmouth.Sound(np.asarray(x, dtype=float), sampling_frequency=sr)
    run(f"random_initializeWithSeedUnsafelyButPredictably ({int(praat_seed)})")
    try:
        manip = call(snd, "To Manipulation", 0.01, PITCH_FLOOR, PITCH_CEILING)
        tier = call(manip, "Extract pitch tier")
        w = (f"(if x < {start - ramp!r} or x > {end + ramp!r} then 0 else if x < {start!r} then "
             f"(x - {start - ramp!r}) / {ramp!r} else if x > {end!r} then ({end + ramp!r} - x) / {ramp!r} "
             f"else 1 fi fi fi)")
        call(tier, "Formula", f"self * 2 ^ ({shift_st!r} * {w} / 12)")
        call([tier, manip], "Replace pitch tier")
        dtier = call(manip, "Extract duration tier")
        for t, v in ((start - ramp, 1.0), (start, 1.0 + slower), (end, 1.0 + slower), (end + ramp, 1.0)):
            call(dtier, "Add point", t, v)
        call([dtier, manip], "Replace duration tier")
        y = call(manip, "Get resynthesis (overlap-add)").values[0]
    finally:
        run("random_initializeSafelyAndUnpredictably ()")
    warp = lambda t: t + slower * (min(max(t - start + ramp, 0.0), ramp) / 2 + min(max(t - start, 0.0), end - start)
                                   + (min(max(t - end, 0.0), ramp) * (1 - min(max(t - end, 0.0), ramp) / ramp / 2)))  # noqa: E731
    new_start, new_end = warp(start), warp(end)
    ty = np.arange(y.size) / sr
    env = np.interp(ty, [0, new_start - ramp, new_start, new_end, new_end + ramp, ty[-1] + 1], [0, 0, 1, 1, 0, 0])
    return y * 10 ** (gain_db * env / 20), (float(new_start), float(new_end))


def stress_labels(t, interval, window: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame labels from a stressed word's time: windows that hear it, and windows far from it.

    Parameters
    ----------
    t : ndarray of shape (T,)
        End times (s) of the detector's windows of length ``window``.
    interval : (float, float)
        The stressed word's time (s).
    window : float
        The detector's window W (s).

    Returns
    -------
    near : ndarray of bool, shape (T,)
        The window ``[t - W, t]`` overlaps the word (a hit is expected there).
    far : ndarray of bool, shape (T,)
        ``t`` is farther than W from the word (false alarms are counted there).
    """
    t = np.asarray(t, dtype=float)
    a, b = interval
    if not (b > a and window > 0):
        raise CuebenchError("stress_labels: need an interval with end > start and a positive window")
    near = (t >= a) & (t - window <= b)
    dist = np.maximum(a - t, 0.0) + np.maximum(t - b, 0.0)
    return near, dist > window

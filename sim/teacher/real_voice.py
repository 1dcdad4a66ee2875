"""The teacher's real voice: narration from recordings of a corpus speaker the default detector never heard.

``--voice real`` (``cuebench demos``, ``cuebench experiment``; :data:`VOICES`): the
simulated teacher speaks with one of :data:`cuebench.sim.teacher.real_corpus.NARRATION_SPEAKERS`,
held out of the default detector's training (:mod:`cuebench.sim.teacher.detector`) and
never enrolled: the robot hears the narration with the detector's cold-start speaker
estimate. The recordings are the speaker's utterances of the real-voice selection,
read from the installed packages at their own rate and resampled to 16 kHz; their
words are not the narration's (the detector hears prosody, not words).

:func:`narrate` places, for each of the two events, one of the speaker's recordings
so that its last word (its last voiced stretch, at most :data:`MAX_WORD` long: a
phrase-final word, as "this" and "there" are) is centred on the event, and stresses
that word by PSOLA (:func:`cuebench.sim.teacher.word_stress.emphasise_word` with
:data:`STRESS`), the rest of the recording resynthesised unchanged. ``stress="swap"``
stresses the word before it instead (heard just before the event, as the espeak
narrator's "take" and "put it"); ``"none"`` stresses nothing (the identity
resynthesis, so that every mode goes through the same processing).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from cuebench.models.common.errors import CuebenchError

from cuebench.sim.teacher.profiles import VOICES

SR = 16000
#: The word-level stress at THIS and THERE: pitch raise (semitones), lengthening, level (dB).
STRESS = {"shift_st": 4.0, "slower": 0.3, "gain_db": 6.0}
MIN_WORD = 0.12        # shortest voiced stretch taken for a word (s)
MAX_WORD = 0.45        # a longer voiced stretch gives its last MAX_WORD seconds
RAMP = 0.02            # emphasise_word's fade (s), also the margin a word keeps from the recording's ends
TAIL = 0.1             # kept after the stressed word (s): the phrase ends with it


def check_voice(voice) -> str:
    """The teacher voice (:data:`VOICES`), ``"espeak"`` for ``None``; a clear error otherwise."""
    voice = "espeak" if voice is None else voice
    if not isinstance(voice, str) or voice not in VOICES:
        raise CuebenchError(f"voice: expected one of {', '.join(VOICES)}, got {voice!r}")
    return voice


def session_speaker(seed: int) -> str:
    """The real voice of a session with cue seed ``seed``: one speaker per teacher, drawn from the seed."""
    from cuebench.sim.teacher.real_corpus import NARRATION_SPEAKERS

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 3]))
    return NARRATION_SPEAKERS[int(rng.integers(len(NARRATION_SPEAKERS)))]


def _words(x: np.ndarray) -> list[tuple[float, float]]:
    """Voiced stretches (Praat AC pitch, 10 ms) of at least MIN_WORD s, each cut to its last MAX_WORD s,
    kept RAMP s away from the recording's ends."""
    import parselmouth
    from cuebench.sim.teacher.real_corpus import PITCH_CEILING, PITCH_FLOOR

    pitch = parselmouth.Sound(x, sampling_frequency=SR).to_pitch_ac(time_step=0.01, pitch_floor=PITCH_FLOOR,
                                                                     pitch_ceiling=PITCH_CEILING)
    voiced = np.r_[False, pitch.selected_array["frequency"] > 0, False]
    edges = np.flatnonzero(np.diff(voiced.astype(int)))
    t = pitch.xs()
    dur, out = x.size / SR, []
    for i, j in zip(edges[::2], edges[1::2]):
        a, b = max(t[i] - 0.005, RAMP), min(t[j - 1] + 0.005, dur - RAMP)
        if b - a >= MIN_WORD:
            out.append((round(float(max(a, b - MAX_WORD)), 4), round(float(b), 4)))
    return out


@lru_cache(maxsize=4)
def recordings(speaker: str) -> tuple:
    """The speaker's usable recordings: ``(median f0, ((audio at 16 kHz, words), ...))``, in selection order.

    Usable: two or more words (:func:`_words`), so that ``stress="swap"`` has a word before the last.
    """
    from cuebench.sim.teacher.real_corpus import (NARRATION_SPEAKERS, _to_sr, load_selection, read_source,
                                                  speaker_medians)

    if speaker not in NARRATION_SPEAKERS:
        raise CuebenchError(f"real voice: unknown speaker {speaker!r} (have {', '.join(NARRATION_SPEAKERS)})")
    items = [it for it in load_selection()["utterances"] if it["speaker"] == speaker]
    median = speaker_medians({"utterances": items})[speaker]
    recs = []
    for it in items:
        x = _to_sr(*read_source(it["source"], it["start"], it["end"]))
        words = _words(x)
        if len(words) >= 2:
            recs.append((x, tuple(words)))
    if len(recs) < 2:
        raise CuebenchError(f"real voice: {speaker} has {len(recs)} recordings with two or more words, need 2")
    return median, tuple(recs)


def _phrase(x, words, median, stress: str, rng) -> tuple[np.ndarray, tuple, list[dict]]:
    """One recording with its last word (``stress="correct"``), the word before (``"swap"``) or none stressed,
    cut TAIL s after the last word; ``(audio, (start, end) of the last word, words placed)`` in its own time."""
    from cuebench.sim.teacher.word_stress import emphasise_word

    target = {"correct": len(words) - 1, "swap": len(words) - 2, "none": len(words) - 1}[stress]
    params = STRESS if stress != "none" else {k: 0.0 for k in STRESS}
    a, b = words[target]
    y, interval = emphasise_word(x, SR, median, a, b, ramp=RAMP, praat_seed=int(rng.integers(2 ** 31)), **params)
    grown = (y.size - x.size) / SR   # the lengthening, all of it before any later word
    placed = []
    for k, (wa, wb) in enumerate(words):
        new = (wa, wb) if k < target else interval if k == target else (wa + grown, wb + grown)
        placed.append({"start": float(new[0]), "end": float(new[1]), "stressed": stress != "none" and k == target})
    key = (placed[-1]["start"], placed[-1]["end"])
    end = min(y.size, int(round((key[1] + TAIL) * SR)))
    return y[:end], key, placed


def narrate(grasp_t: float, release_t: float, duration: float, voice: str | None = None,
            rng: np.random.Generator | None = None, stress: str = "correct", return_segments: bool = False):
    """The teacher's narration for one demonstration in a real voice, stressed at the two events.

    Parameters
    ----------
    grasp_t, release_t : float
        Event times (s) on the recording's own clock; the centres of the two phrases' last
        words fall on them.
    duration : float
        Length of the recording (s), 1 to 600.
    voice : str, optional
        One of :data:`cuebench.sim.teacher.real_corpus.NARRATION_SPEAKERS` (default the first).
    rng : numpy.random.Generator, optional
        Which recordings, Praat's seeds, the level jitter (+-1.5 dB) and the noise floor
        (-60 dBFS); ``None`` means ``default_rng(0)``.
    stress : {"correct", "swap", "none"}
        As :func:`cuebench.sim.teacher.voice.narrate` (module docstring).
    return_segments : bool
        Also return the placed words as dicts ``{"word", "start", "end", "stressed"}`` (s).

    Returns
    -------
    audio : ndarray of shape (n,), float32
        ``n = round(duration * 16000)``.
    sr : int
        16000.
    segments : list of dict, optional
    """
    from cuebench.sim.teacher.real_corpus import NARRATION_SPEAKERS
    from cuebench.sim.teacher.voice import _check_narration

    speaker = NARRATION_SPEAKERS[0] if voice is None else voice
    grasp_t, release_t, duration, _ = _check_narration(grasp_t, release_t, duration, None, stress)
    median, recs = recordings(speaker)
    rng = np.random.default_rng(0) if rng is None else rng
    n = int(round(duration * SR))
    out = np.zeros(n + 10 * SR)   # slack for a phrase running past the end
    segments, busy_until = [], 0
    for event, pick in zip((grasp_t, release_t), rng.choice(len(recs), size=2, replace=False)):
        y, key, placed = _phrase(*recs[pick], median, stress, rng)
        offset = event - (key[0] + key[1]) / 2
        i0 = int(round(offset * SR))
        # a phrase starts no earlier than the recording, nor before the previous phrase ended (events
        # close together cut the lead words of the second phrase, never its stressed word)
        cut = max(min(max(0, busy_until - i0), int(key[0] * SR)), -i0)
        seg = y[cut:] * 10 ** (rng.uniform(-1.5, 1.5) / 20)
        out[i0 + cut: i0 + cut + seg.size] += seg
        busy_until = i0 + cut + seg.size
        segments += [{"word": f"{speaker} word {k + 1}", "start": w["start"] + offset, "end": w["end"] + offset,
                      "stressed": w["stressed"]} for k, w in enumerate(placed) if w["start"] * SR >= cut]
    out = out[:n] + rng.normal(0.0, 1e-3, size=n)   # faint noise floor (-60 dBFS), as the espeak narration's
    audio = out.astype(np.float32)
    return (audio, SR, segments) if return_segments else (audio, SR)

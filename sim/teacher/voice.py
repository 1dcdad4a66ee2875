"""The teacher's voice: speech corpus (Table III's training utterances) and narration (Fig. 7).

Corpus
------
``python -m cuebench.sim.teacher.voice --regenerate`` rebuilds ``data/raw/speech/`` with
espeak-ng (installed with apt-get when missing) from the tables below, fully
determined by :data:`SEED`. What changes pitch and energy in espeak-ng 1.51 is
SSML ``<prosody pitch= range= volume= rate=>`` (capitals change nothing;
``<emphasis>`` raises intensity but lowers f0), so attentional bids are
rendered with raised pitch, a high pitch range, +4..8 dB and a slower rate,
neutral sentences with a low-to-medium range at the voice's own level.
Layout (16 kHz mono 16-bit PCM)::

    train/attentional/*.wav   10 bids ("Look here!", ...), training voices
    train/neutral/*.wav       10 instruction-like sentences, training voices
    heldout/{attentional,neutral}/*.wav   other phrases and other voices
    narration/<voice>/<word>[_stressed].wav   pieces of the narration
    manifest.json             text, voice, SSML and split of every file

The WAVs are committed, so nothing here needs espeak-ng at run time.

Narration
---------
:func:`narrate` composes "You take THIS and you put it THERE" from the
committed word pieces on a recording of the demonstration's duration, with
the centre of the stressed words at the grasp and release times (Fig. 7's
first row), a little timing and level jitter and a faint noise floor from
the caller's generator. :func:`listened_state` is what a listener knows of a
narration voice after hearing its neutral corpus sentences: the running
speaker estimate a speaker-normalised detector hears the narration with.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from functools import lru_cache
from math import gcd
from pathlib import Path

import numpy as np
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path, write_json
from cuebench.models.cues.prosody import extract, read_wav, running_state_of
from cuebench.sim.paths import raw_dir

SR = 16000
SEED = 20090404
CORPUS = raw_dir("speech")

TRAIN_VOICES = ("en-us", "en-us+f3")
HELDOUT_VOICES = ("en-gb+m3", "en-gb-scotland+f2", "en-029+m5", "en-us+f5")
NARRATION_VOICES = ("en-us", "en-us+f3", "en-gb+m3")

TRAIN_ATTENTIONAL = ("Look here!", "Watch this!", "Look at this!", "See this one!", "Over here!",
                     "Pay attention!", "Look!", "This one!", "Right here!", "Watch me!")
TRAIN_NEUTRAL = ("Place the cylinder next to the box.", "The robot moves its arm slowly.",
                 "Open the gripper before grasping.", "The table is about one meter wide.",
                 "Move the hand to the left side.", "Then close the fingers gently.",
                 "The cube stays on the table.", "Lift the object a few centimeters.",
                 "Turn the wrist a little bit.", "Put the arm back in its rest position.")
HELDOUT_ATTENTIONAL = ("Look over there!", "Watch carefully!", "Here it is!", "Check this out!",
                       "Look at that!", "Now watch!", "See here!", "Just there!", "Take a look!",
                       "Watch out!", "Pay attention here!", "Over there, look!")
HELDOUT_NEUTRAL = ("The box is made of wood.", "Wait until the arm has stopped.",
                   "The second object is yellow.", "Keep the elbow close to the body.",
                   "This task has two steps.", "The camera looks at the table.",
                   "Release it when you are done.", "Repeat the movement five times.",
                   "The gripper has two fingers.", "Move slowly toward the edge.",
                   "The light in the room is dim.", "Place it near the center.")

# narration: "You take THIS and you put it THERE"; stress variants for robustness studies
PHRASE_1 = ("you", "take", "this")
PHRASE_2 = ("and you", "put it", "there")
STRESSABLE = ("take", "this", "put it", "there")
STRESS_MODES = ("correct", "swap", "none")


def _ssml(text: str, kind: str, rng: np.random.Generator) -> str:
    if kind == "attentional":
        pitch = int(rng.integers(35, 61))
        rng_ = ("high", "x-high")[int(rng.integers(0, 2))]
        vol = int(rng.integers(4, 9))
        rate = int(rng.integers(78, 96))
        return (f'<speak><prosody pitch="+{pitch}%" range="{rng_}" volume="+{vol}dB" rate="{rate}%">'
                f"{text}</prosody></speak>")
    pitch = int(rng.integers(-8, 6))
    rng_ = ("low", "medium")[int(rng.integers(0, 2))]
    rate = int(rng.integers(100, 116))
    return f'<speak><prosody pitch="{pitch:+d}%" range="{rng_}" rate="{rate}%">{text}</prosody></speak>'


# ----------------------------------------------------------------------------- generation

def ensure_espeak() -> str:
    """Path of espeak-ng, installing the Debian package when missing."""
    exe = shutil.which("espeak-ng")
    if exe:
        return exe
    print("espeak-ng not found; installing it with apt-get", file=sys.stderr)
    try:
        subprocess.run(["apt-get", "update", "-qq"], check=True)
        subprocess.run(["apt-get", "install", "-y", "-qq", "espeak-ng"], check=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        raise CuebenchError(f"espeak-ng is missing and apt-get could not install it ({exc})") from None
    exe = shutil.which("espeak-ng")
    if not exe:
        raise CuebenchError("espeak-ng still not on PATH after apt-get install")
    return exe


def synthesize(ssml: str, voice: str, exe: str | None = None) -> np.ndarray:
    """espeak-ng rendering of an SSML string as 16 kHz float64, silence trimmed to 50 ms margins."""
    from scipy.io import wavfile
    from scipy.signal import resample_poly

    exe = exe or ensure_espeak()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "u.wav"
        subprocess.run([exe, "-m", "-v", voice, "-w", str(out), ssml], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        sr, data = wavfile.read(out)
    x = data.astype(float) / 32768.0
    g = gcd(SR, sr)
    x = resample_poly(x, SR // g, sr // g)
    return _trim(x)


def _trim(x: np.ndarray, margin: float = 0.05, floor_db: float = -45.0) -> np.ndarray:
    """Cut leading/trailing silence (10 ms frames below floor_db re the peak), keeping margins."""
    hop = SR // 100
    n = x.size // hop
    if n == 0:
        return x
    rms = np.sqrt(np.mean(x[: n * hop].reshape(n, hop) ** 2, axis=1)) + 1e-12
    loud = np.flatnonzero(20 * np.log10(rms / rms.max()) > floor_db)
    if loud.size == 0:
        return x
    m = int(margin * SR)
    return x[max(0, loud[0] * hop - m): min(x.size, (loud[-1] + 1) * hop + m)]


def _write_wav(path: Path, x: np.ndarray) -> None:
    from scipy.io import wavfile
    pcm = np.clip(np.rint(x * 32767), -32768, 32767).astype(np.int16)
    with atomic_path(path, suffix=".wav") as tmp:
        wavfile.write(tmp, SR, pcm)


def regenerate(out: Path = CORPUS, seed: int = SEED) -> dict:
    """Rebuild the speech corpus under ``out`` (see module docstring); returns the manifest."""
    exe = ensure_espeak()
    version = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout.strip()
    rng = np.random.default_rng(seed)
    out = Path(out)
    for sub in ("train", "heldout", "narration"):
        shutil.rmtree(out / sub, ignore_errors=True)
    items = []
    plan = [("train", "attentional", TRAIN_ATTENTIONAL, TRAIN_VOICES),
            ("train", "neutral", TRAIN_NEUTRAL, TRAIN_VOICES),
            ("heldout", "attentional", HELDOUT_ATTENTIONAL, HELDOUT_VOICES),
            ("heldout", "neutral", HELDOUT_NEUTRAL, HELDOUT_VOICES)]
    for split, label, texts, voices in plan:
        for i, text in enumerate(texts):
            voice = voices[i % len(voices)]
            ssml = _ssml(text, label, rng)
            rel = Path(split) / label / f"{label[0]}{i + 1:02d}.wav"
            x = synthesize(ssml, voice, exe)
            _write_wav(out / rel, x)
            items.append({"file": rel.as_posix(), "split": split, "label": label, "text": text,
                          "voice": voice, "ssml": ssml, "duration": round(x.size / SR, 3)})
    pieces = []
    for voice in NARRATION_VOICES:
        for word in PHRASE_1 + PHRASE_2:
            for stressed in ((False, True) if word in STRESSABLE else (False,)):
                if stressed:
                    ssml = (f'<speak><prosody pitch="+50%" range="x-high" volume="+6dB" rate="80%">'
                            f"{word}!</prosody></speak>")
                else:
                    ssml = f'<speak><prosody range="low" rate="105%">{word}</prosody></speak>'
                x = synthesize(ssml, voice, exe)
                rel = Path("narration") / voice.replace("+", "_") / f"{_slug(word)}{'_stressed' if stressed else ''}.wav"
                _write_wav(out / rel, _trim(x, margin=0.01))
                pieces.append({"file": rel.as_posix(), "voice": voice, "word": word, "stressed": stressed,
                               "ssml": ssml})
    manifest = {"sample_rate": SR, "format": "16-bit PCM mono WAV", "generator": version, "seed": seed,
                "utterances": items, "narration": {"voices": list(NARRATION_VOICES), "pieces": pieces}}
    write_json(manifest, out / "manifest.json")
    _pieces.cache_clear()
    return manifest


def _slug(word: str) -> str:
    return word.replace(" ", "_")


# ----------------------------------------------------------------------------- narration

@lru_cache(maxsize=8)
def _pieces(voice: str, root: str = str(CORPUS)) -> dict:

    folder = Path(root) / "narration" / voice.replace("+", "_")
    if not folder.is_dir():
        raise CuebenchError(f"no narration pieces for voice {voice!r} (have {', '.join(NARRATION_VOICES)})")
    out = {}
    for word in PHRASE_1 + PHRASE_2:
        for stressed in ((False, True) if word in STRESSABLE else (False,)):
            path = folder / f"{_slug(word)}{'_stressed' if stressed else ''}.wav"
            audio, _ = read_wav(path)
            out[(word, stressed)] = audio.astype(np.float32)
    return out


def _check_narration(grasp_t, release_t, duration, voice, stress):
    """Validated (grasp_t, release_t, duration, voice) of :func:`narrate`."""
    try:
        grasp_t, release_t, duration = float(grasp_t), float(release_t), float(duration)
    except (TypeError, ValueError):
        raise CuebenchError("narrate: grasp_t, release_t and duration must be numbers") from None
    if not all(np.isfinite([grasp_t, release_t, duration])):
        raise CuebenchError("narrate: times must be finite")
    if not 1.0 <= duration <= 600.0:
        raise CuebenchError(f"narrate: duration must lie in [1, 600] s, got {duration}")
    if not 0.0 <= grasp_t < release_t <= duration:
        raise CuebenchError(f"narrate: need 0 <= grasp_t < release_t <= duration, got "
                            f"{grasp_t}, {release_t}, {duration}")
    if stress not in STRESS_MODES:
        raise CuebenchError(f"narrate: stress must be one of {', '.join(STRESS_MODES)}, got {stress!r}")
    voice = NARRATION_VOICES[0] if voice is None else voice
    if voice not in NARRATION_VOICES:
        raise CuebenchError(f"narrate: unknown voice {voice!r} (have {', '.join(NARRATION_VOICES)})")
    return grasp_t, release_t, duration, voice


def narrate(grasp_t: float, release_t: float, duration: float, voice: str | None = None,
            rng: np.random.Generator | None = None, stress: str = "correct", return_segments: bool = False):
    """The teacher's narration "You take THIS and you put it THERE" for one demonstration.

    Parameters
    ----------
    grasp_t, release_t : float
        Event times (s) on the recording's own clock; the centres of the
        stressed words "THIS" and "THERE" fall on them.
    duration : float
        Length of the recording (s), 1 to 600.
    voice : str, optional
        One of :data:`NARRATION_VOICES` (default: the first, a training voice).
    rng : numpy.random.Generator, optional
        Source of the jitter (gaps between words +-40 ms, level +-1.5 dB) and
        of the noise floor (-60 dBFS); ``None`` means ``default_rng(0)``.
    stress : {"correct", "swap", "none"}
        "swap" stresses "take" and "put it" instead (the wrong words, heard
        just before each event); "none" stresses nothing.
    return_segments : bool
        Also return the placed words as a list of dicts
        ``{"word", "start", "end", "stressed"}`` (seconds).

    Returns
    -------
    audio : ndarray of shape (n,), float32
        ``n = round(duration * 16000)``.
    sr : int
        16000.
    segments : list of dict, optional
    """
    grasp_t, release_t, duration, voice = _check_narration(grasp_t, release_t, duration, voice, stress)
    rng = np.random.default_rng(0) if rng is None else rng
    pieces = _pieces(voice)
    stressed_words = {"correct": ("this", "there"), "swap": ("take", "put it"), "none": ()}[stress]
    n = int(round(duration * SR))
    out = np.zeros(n + 4 * SR, dtype=np.float64)  # slack for words running past the end
    segments = []

    def place(word, start):
        s = word in stressed_words
        x = pieces[(word, s)] * 10 ** (rng.uniform(-1.5, 1.5) / 20)
        i0 = int(round(start * SR))
        j0 = max(0, -i0)  # a word starting before 0 is cut at the start
        seg = x[j0:]
        i0 = max(0, i0)
        out[i0: i0 + seg.size] += seg
        segments.append({"word": word, "start": i0 / SR, "end": (i0 + seg.size) / SR, "stressed": s})
        return (i0 + seg.size) / SR

    for phrase, event in ((PHRASE_1, grasp_t), (PHRASE_2, release_t)):
        *lead, key = phrase
        key_len = pieces[(key, key in stressed_words)].size / SR
        key_start = event - key_len / 2
        # lead words end just before the key word, with small random gaps
        gaps = rng.uniform(0.03, 0.11, size=len(lead))
        lens = np.array([pieces[(w, w in stressed_words)].size / SR for w in lead])
        starts = key_start - np.cumsum((lens + gaps)[::-1])[::-1]
        for w, st in zip(lead, starts):
            place(w, st)
        place(key, key_start)
    out = out[:n]
    out += rng.normal(0.0, 1e-3, size=n)  # faint noise floor (-60 dBFS): no digital silence
    segments.sort(key=lambda d: d["start"])
    audio = out.astype(np.float32)
    return (audio, SR, segments) if return_segments else (audio, SR)


@lru_cache(maxsize=16)
def _listened_state(voice: str, method: str, root: str) -> tuple:
    m = manifest(Path(root))
    files = [u["file"] for u in m["utterances"] if u["voice"] == voice and u["label"] == "neutral"]
    if not files:
        raise CuebenchError(f"no neutral corpus sentences of voice {voice!r} to listen to")
    return running_state_of([extract(*read_wav(Path(root) / f), method=method) for f in files])


def listened_state(voice: str | None = None, method: str = "ac", root: Path = CORPUS) -> tuple:
    """Running speaker estimate after hearing the neutral corpus sentences of a narration voice.

    A robot taught by this teacher has heard them speak before the demonstrations (the neutral
    sentences of ``raw/speech`` in that voice: 5 for the training voices, 3 for the held-out one);
    pass the result as ``running`` to :meth:`cuebench.models.cues.prosody.SpeechDetector.attention`.

    Parameters
    ----------
    voice : str, optional
        One of :data:`NARRATION_VOICES` (default the first, as :func:`narrate`).
    method : {"ac", "shs", "shr"}
        Pitch tracker of the detector that listens.

    Returns
    -------
    tuple
        ``(count, sums, sums of squares)`` of the voiced (semitone, dB) frames.
    """
    voice = NARRATION_VOICES[0] if voice is None else voice
    if voice not in NARRATION_VOICES:
        raise CuebenchError(f"unknown narration voice {voice!r} (have {', '.join(NARRATION_VOICES)})")
    nv, s1, s2 = _listened_state(voice, str(method), str(root))
    return nv, s1.copy(), s2.copy()


def manifest(root: Path = CORPUS) -> dict:
    """The corpus manifest (file list with text, voice, SSML and split)."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise CuebenchError(f"{path}: missing; run python -m cuebench.sim.teacher.voice --regenerate")
    return json.loads(path.read_text())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cuebench.sim.teacher.voice", description=__doc__.splitlines()[0])
    parser.add_argument("--regenerate", action="store_true", help="rebuild data/raw/speech with espeak-ng")
    parser.add_argument("--out", type=Path, default=CORPUS, help="corpus folder (default data/raw/speech)")
    args = parser.parse_args(argv)
    if not args.regenerate:
        parser.print_help()
        return 0
    try:
        m = regenerate(args.out)
    except CuebenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    total = sum(p.stat().st_size for p in Path(args.out).rglob("*.wav"))
    print(f"{len(m['utterances'])} utterances, {len(m['narration']['pieces'])} narration pieces, "
          f"{total / 1e6:.2f} MB in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Real-voice speech corpus: recorded speakers, neutral and PSOLA-made attentional twins.

Sources (Debian packages the Makefile installs, read where ``dpkg -L`` puts them)
--------------------------------------------------------------------------------
Every file is a human recording by its package's word: Asterisk prompt sets name
their voice (``<lang>_<sex>_<name>`` folders; Menardi's copyright file names the
woman who recorded it) and Fish Fillets NG's language packs are "spoken
dialogs"; codec2's examples are its test recordings, named by radio call signs
and first names (its documentation does not describe them).

* ``asterisk-core-sounds-{en,es,fr,it,ru}-wav``, ``asterisk-prompt-it-menardi-wav``:
  professional IVR prompts, 8 kHz, one folder per voice,
  ``/usr/share/asterisk/sounds/<lang>_<sex>_<name>/``. en_US and es_MX are the same
  woman (Allison), so utterances are grouped by *speaker*, not by language.
  (``asterisk-prompt-es-co`` and ``asterisk-prompt-fr-armelle`` are human voices too
  but install into the ``es`` and ``fr`` links of the core sets, so they are not used.)
* ``codec2-examples``: codec2's test recordings (8 kHz; ``speech_orig_16k`` at
  16 kHz), one speaker per file name. The long ones (``ve9qrp``, ``vk5qi``,
  ``speech_orig_16k``) are cut at their quietest moments into 2-4.5 s utterances
  and evaluated; single-phrase clips (``hts1a``, ``g3plx``, ...) are training
  voices only. Codec outputs (``f2400``), concatenations (``all``) and files that
  name no speaker are not used. Language: assumed English (the package does not say).
* ``fillets-ng-data-{cs,nl}`` (with ``fillets-ng-data``'s dialog scripts): acted
  Czech and Dutch game dialog, 22.05 kHz Ogg Vorbis. The scripts
  ``script/<level>/dialogs_<lang>.lua`` name each line's character by its font;
  a speaker is one character in one language (:data:`FILLETS_SPEAKERS`).

Sex: from the folder name where it says, otherwise *estimated* from the speaker's
median f0 (above :data:`FEMALE_F0`: female), and the manifest says which
(``sex_source``, likewise ``speaker_source`` and ``language_source``). Each
speaker has at most :data:`PER_SPEAKER` utterances. :data:`DEVELOPMENT` names the
development speakers (one per source) on which design choices are made; the
other evaluation speakers are ``heldout``. ``pocketsphinx-testdata`` and the
``alsa-utils`` samples are reserved for an evaluation outside the project.

The selection (which source file, or which stretch of it, is which utterance)
is ``raw/real_speech/selection.json``, committed and regenerated
deterministically from the installed packages by
``python -m cuebench.sim.teacher.real_corpus --select`` (sorted listings,
seeded draws).

The two classes
---------------
Every selected utterance gives a pair, same speaker and same words:

* neutral: Praat PSOLA resynthesis (parselmouth ``Manipulation``, overlap-add)
  with the identity manipulation, so that resynthesis artefacts cannot tell
  the classes apart;
* attentional: the same resynthesis with the pitch tier raised by
  ``shift_st`` semitones and its excursions around the speaker's median f0
  multiplied by ``range_factor``, the duration tier stretched by
  ``1 + slower`` and the result amplified by ``gain_db``, drawn per utterance
  from :data:`BID_RANGES` (an attentional bid to a child or a robot).

The audio is derived data (:data:`REAL_CORPUS`, a folder under
``processed/real_speech``, built by :func:`build` and keyed by the selection,
the parameters and this code); its ``manifest.json`` lists every file with
speaker, language, sex, source path, source and stored rate, label and
manipulation. WAVs are 16 kHz mono float32 (the +9 dB bids would clip as
16-bit PCM).
"""
from __future__ import annotations

import argparse
import shutil
import sys
import wave
from pathlib import Path

import numpy as np
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path, write_json
from cuebench.sim.derived import Derived, ensure, file_digest, source_digest
from cuebench.sim.paths import raw_dir

SR = 16000
SEED = 20261216
ASTERISK = Path("/usr/share/asterisk/sounds")
CODEC2 = Path("/usr/share/codec2")
FILLETS = Path("/usr/share/games/fillets-ng")
PER_SPEAKER = 8            # utterances per speaker at most (the build stays cheap)
#: speaker -> (sex, [(language, folder under ASTERISK)], how the speaker and sex are known)
ASTERISK_SPEAKERS = {
    "allison": ("f", [("en", "en_US_f_Allison"), ("es", "es_MX_f_Allison")],
                "folder names en_US_f_Allison, es_MX_f_Allison: one woman in two languages"),
    "june": ("f", [("fr", "fr_CA_f_June")], "folder name fr_CA_f_June"),
    "carlo": ("m", [("it", "it_IT_m_Carlo")], "folder name it_IT_m_Carlo"),
    "ivrvoice_ru": ("f", [("ru", "ru_RU_f_IvrvoiceRU")], "folder name ru_RU_f_IvrvoiceRU"),
    "menardi": ("f", [("it", "it_IT_f_Menardi")],
                "folder name it_IT_f_Menardi; copyright file: recorded by Marco Menardi and Paola Dal Zot (the voice)"),
}
# cut into utterances; evaluated (david4 and vk2tpm_004, radio recordings too, have no 2-4.5 s stretch
# that Praat calls 30 % voiced)
CODEC2_LONG = ("wav/ve9qrp.wav", "wav/vk5qi.wav", "raw/speech_orig_16k.wav")
# one clip each; training only
CODEC2_SHORT = ("wav/hts1a.wav", "wav/hts2a.wav", "wav/forig.wav", "wav/morig.wav", "wav/mmt1.wav",
                "wav/big_dog.wav", "raw/g3plx.raw", "raw/kristoff.raw")
#: Fish Fillets NG dialog speakers: name -> (language, font of the dialog script, levels or None for all).
#: The dialog scripts (script/<level>/dialogs_<lang>.lua) name each line's character by its font; one
#: character is taken to be one actor per language (the same actor may voice several characters).
FILLETS_SPEAKERS = {
    "fillets_cs_small": ("cs", "font_small", None), "fillets_cs_big": ("cs", "font_big", None),
    "fillets_nl_small": ("nl", "font_small", None), "fillets_nl_big": ("nl", "font_big", None),
    "fillets_cs_god_cyan": ("cs", "font_cyan", ("gods",)), "fillets_cs_god_yellow": ("cs", "font_yellow", ("gods",)),
}
#: development speakers (one per source), for every design choice; the others are reported on
DEVELOPMENT = ("june", "codec2_vk5qi", "fillets_nl_small")
#: the simulated teacher's real voices (``--voice real``, :mod:`cuebench.sim.teacher.real_voice`), left out of
#: the default detector's training: :func:`narration_speakers`'s rule, which looks at no detector result
NARRATION_SPEAKERS = ("fillets_nl_big", "fillets_cs_small")
NARRATION_MIN_RATE = 16000  # source rate (Hz) a narration voice needs: no telephone band
PACKAGES = ("asterisk-core-sounds-en-wav", "asterisk-core-sounds-es-wav", "asterisk-core-sounds-fr-wav",
            "asterisk-core-sounds-it-wav", "asterisk-core-sounds-ru-wav", "asterisk-prompt-it-menardi-wav",
            "codec2-examples", "fillets-ng-data", "fillets-ng-data-cs", "fillets-ng-data-nl")
CONDITIONS = {"asterisk": "telephone band (8 kHz), professional IVR prompts, read",
              "codec2": "codec2 test recordings (8 kHz telephone band, radio; one at 16 kHz)",
              "fillets": "acted game dialog, 22.05 kHz"}
DURATION = (1.2, 5.0)      # accepted utterance length (s)
MIN_VOICED = 0.3           # fraction of voiced 10 ms frames an utterance needs
FEMALE_F0 = 165.0          # median f0 above which a speaker of no stated sex is estimated female
#: uniform ranges of the attentional manipulation, per utterance
BID_RANGES = {"shift_st": (2.0, 8.0), "range_factor": (1.3, 2.5), "slower": (0.05, 0.25), "gain_db": (3.0, 9.0)}
PITCH_FLOOR, PITCH_CEILING = 75.0, 600.0
SELECTION = "real_speech/selection.json"


# ----------------------------------------------------------------------------- reading sources

def read_source(path, start: float = 0.0, end: float | None = None) -> tuple[np.ndarray, int]:
    """A source recording (PCM WAV, Ogg Vorbis, or codec2 ``.raw`` 8 kHz s16le) as float64 mono at its own rate."""
    path = Path(path)
    if not path.is_file():
        raise CuebenchError(f"{path}: missing source recording (run `make voices` to install the packages)")
    if path.suffix == ".raw":
        x, sr = np.fromfile(path, dtype="<i2").astype(float) / 32768.0, 8000
    elif path.suffix == ".ogg":
        import soundfile
        x, sr = soundfile.read(str(path), dtype="float64", always_2d=True)
        x = x.mean(axis=1)
    else:
        with wave.open(str(path)) as w:
            if w.getsampwidth() != 2:
                raise CuebenchError(f"{path}: expected 16-bit PCM")
            sr = w.getframerate()
            x = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(float) / 32768.0
            if w.getnchannels() > 1:
                x = x.reshape(-1, w.getnchannels()).mean(axis=1)
    i0 = int(round(start * sr))
    i1 = x.size if end is None else int(round(end * sr))
    return x[i0:i1], sr


def _duration(path: Path) -> float:
    if path.suffix == ".ogg":
        import soundfile
        return soundfile.info(str(path)).duration
    with wave.open(str(path)) as w:
        return w.getnframes() / w.getframerate()


def _praat_pitch(x, sr):
    import parselmouth
    snd = parselmouth.Sound(x, sampling_frequency=sr)
    p = snd.to_pitch_ac(time_step=0.01, pitch_floor=PITCH_FLOOR, pitch_ceiling=PITCH_CEILING)
    return p.selected_array["frequency"]


def cut_points(x, sr, span=(2.0, 4.5)) -> list[tuple[float, float]]:
    """Cut a long recording into utterances of ``span`` seconds at its quietest moments.

    Greedy from the start: each cut is the frame of least energy (10 ms RMS smoothed over
    100 ms) between ``span[0]`` and ``span[1]`` after the previous cut; radio recordings have
    no silent pauses to find with a fixed floor, but their breaths are the quietest frames.
    """
    hop = sr // 100
    n = x.size // hop
    rms = np.sqrt(np.mean(x[: n * hop].reshape(n, hop) ** 2, axis=1))
    smooth = np.convolve(rms, np.ones(10) / 10, mode="same")
    lo, hi = int(span[0] * 100), int(span[1] * 100)
    cuts, i = [], 0
    while n - i > hi:
        j = i + lo + int(np.argmin(smooth[i + lo: i + hi]))
        cuts.append((i / 100, j / 100))
        i = j
    if n - i >= lo:
        cuts.append((i / 100, n / 100))
    return cuts


# ----------------------------------------------------------------------------- selection

def _voiced_ok(x, sr) -> bool:
    return np.mean(_praat_pitch(x, sr) > 0) >= MIN_VOICED


def _draw_usable(cands: list[Path], k: int, rng, where: str) -> list[Path]:
    """``k`` candidates in a seeded random order that are long enough and voiced enough, in listing order."""
    cands = [c for c in cands if DURATION[0] <= _duration(c) <= DURATION[1]]
    chosen = []
    for i in rng.permutation(len(cands)):
        if _voiced_ok(*read_source(cands[i])):
            chosen.append(int(i))
            if len(chosen) == k:
                return [cands[i] for i in sorted(chosen)]
    raise CuebenchError(f"{where}: only {len(chosen)} usable recordings, need {k}")


def _estimated_sex(f0s) -> tuple[str, str]:
    f0 = np.concatenate([f[f > 0] for f in f0s])
    med = float(np.median(f0))
    return ("f" if med > FEMALE_F0 else "m"), f"estimated from the median f0 ({med:.0f} Hz; above {FEMALE_F0:.0f}: f)"


def _asterisk_items(rng) -> list[dict]:
    items = []
    for speaker, (sex, folders, how) in ASTERISK_SPEAKERS.items():
        k = PER_SPEAKER // len(folders)
        for lang, folder in folders:
            for f in _draw_usable(sorted((ASTERISK / folder).glob("*.wav")), k, rng, folder):
                items.append({"speaker": speaker, "language": lang, "sex": sex, "source_set": "asterisk",
                              "speaker_source": how, "language_source": f"folder name {folder}",
                              "sex_source": how, "source": str(f), "start": 0.0, "end": None})
    return items


def _codec2_items(rng) -> list[dict]:
    items = []
    for rel in CODEC2_LONG + CODEC2_SHORT:
        path = CODEC2 / rel
        x, sr = read_source(path)
        if rel in CODEC2_SHORT:
            spans = [(0.0, None)]
        else:
            spans = [s for s in cut_points(x, sr) if _voiced_ok(*read_source(path, *s))]
            if len(spans) > PER_SPEAKER:
                spans = [spans[i] for i in sorted(rng.choice(len(spans), size=PER_SPEAKER, replace=False))]
        sex, how = _estimated_sex([_praat_pitch(x, sr)])
        for a, b in spans:
            items.append({"speaker": f"codec2_{path.stem}", "language": "en", "sex": sex, "source_set": "codec2",
                          "speaker_source": f"file name {path.name} (one recording, one speaker)",
                          "language_source": "assumed English: the package does not say", "sex_source": how,
                          "source": str(path), "start": round(a, 3), "end": None if b is None else round(b, 3)})
    return items


def fillets_lines(language: str, font: str, levels=None) -> list[Path]:
    """Sound files of one Fish Fillets NG character: the lines its dialog scripts give ``font``, sorted."""
    import re
    pat = re.compile(r'dialogId\("([^"]+)",\s*"([^"]*)"')
    out = []
    for script in sorted((FILLETS / "script").glob(f"*/dialogs_{language}.lua")):
        level = script.parent.name
        if levels is not None and level not in levels:
            continue
        for line_id, f in pat.findall(script.read_text(encoding="utf-8")):
            path = FILLETS / "sound" / level / language / f"{line_id}.ogg"
            if f == font and path.is_file():
                out.append(path)
    return sorted(set(out))


def _fillets_items(rng) -> list[dict]:
    items = []
    for speaker, (lang, font, levels) in FILLETS_SPEAKERS.items():
        files = _draw_usable(fillets_lines(lang, font, levels), PER_SPEAKER, rng, speaker)
        sex, how = _estimated_sex([_praat_pitch(*read_source(f)) for f in files])
        where = "" if levels is None else f" in level {', '.join(levels)}"
        for f in files:
            items.append({"speaker": speaker, "language": lang, "sex": sex, "source_set": "fillets",
                          "speaker_source": f"dialog script dialogs_{lang}.lua: character of {font}{where}",
                          "language_source": f"package fillets-ng-data-{lang} and folder sound/*/{lang}",
                          "sex_source": how, "source": str(f), "start": 0.0, "end": None})
    return items


def select(seed: int = SEED) -> dict:
    """The deterministic selection of source utterances from the installed packages."""
    rng = np.random.default_rng(seed)
    items = _asterisk_items(rng) + _codec2_items(rng) + _fillets_items(rng)
    counts = {}
    for it in items:
        counts[it["speaker"]] = counts.get(it["speaker"], 0) + 1
    for i, it in enumerate(items):
        it["id"] = f"{it['speaker']}_{i:03d}"
        it["condition"] = CONDITIONS[it["source_set"]]
        it["role"] = "training" if counts[it["speaker"]] < 3 else "evaluation"
        it["split"] = ("training" if it["role"] == "training" else
                       "development" if it["speaker"] in DEVELOPMENT else "heldout")
    return {"seed": seed, "duration_range_s": list(DURATION), "min_voiced_fraction": MIN_VOICED,
            "per_speaker": PER_SPEAKER, "development": list(DEVELOPMENT), "packages": list(PACKAGES),
            "conditions": CONDITIONS, "utterances": items}


def narration_speakers(selection: dict) -> tuple[str, ...]:
    """The rule behind :data:`NARRATION_SPEAKERS`: among the held-out speakers (evaluated, not development)
    whose recordings are all at >= :data:`NARRATION_MIN_RATE`, the man and the woman with the most selected
    (neutral) audio, the man first; ties go to the name first in sorted order."""
    seconds: dict[str, float] = {}
    lowest_rate: dict[str, int] = {}
    sexes: dict[str, str] = {}
    for it in selection["utterances"]:
        if it["split"] != "heldout":
            continue
        x, sr = read_source(it["source"], it["start"], it["end"])
        s = it["speaker"]
        seconds[s] = seconds.get(s, 0.0) + x.size / sr
        lowest_rate[s] = min(lowest_rate.get(s, sr), sr)
        sexes[s] = it["sex"]
    out = []
    for sex in ("m", "f"):
        cands = sorted((-v, s) for s, v in seconds.items() if sexes[s] == sex and lowest_rate[s] >= NARRATION_MIN_RATE)
        if cands:
            out.append(cands[0][1])
    if not out:
        raise CuebenchError(f"no held-out speaker recorded at >= {NARRATION_MIN_RATE} Hz to narrate")
    return tuple(out)


def selection_path() -> Path:
    return raw_dir(SELECTION)


def load_selection(path=None) -> dict:
    import json
    path = Path(path) if path is not None else selection_path()
    if not path.is_file():
        raise CuebenchError(f"{path}: missing real-speech selection (python -m cuebench.sim.teacher.real_corpus "
                            "--select writes it)")
    return json.loads(path.read_text())


# ----------------------------------------------------------------------------- resynthesis

def resynthesize(x, sr, median_f0: float, shift_st: float = 0.0, range_factor: float = 1.0,
                 slower: float = 0.0, gain_db: float = 0.0, praat_seed: int = 0) -> np.ndarray:
    """PSOLA resynthesis (Praat ``Manipulation``, overlap-add) with an optional prosodic bid.

    Parameters
    ----------
    x : ndarray of shape (n,)
    sr : int
    median_f0 : float
        The speaker's median f0 (Hz): the centre the pitch range is expanded around.
    shift_st : float
        Pitch raise in semitones.
    range_factor : float
        Factor on the excursions (in semitones) around ``median_f0``.
    slower : float
        Relative lengthening (0.1: 10 % slower).
    gain_db : float
        Amplification.
    praat_seed : int
        Seed of Praat's random generator, which places the pseudo-periods of
        unvoiced stretches (reset to unpredictable afterwards): same seed, same samples.

    Returns
    -------
    ndarray of shape (m,)
        At ``sr``; ``shift_st = slower = gain_db = 0, range_factor = 1`` is the identity manipulation.
    """
    import parselmouth
    from parselmouth.praat import call, run

    if not (np.isfinite(median_f0) and median_f0 > 0 and range_factor > 0 and slower > -1):
        raise CuebenchError("resynthesize: need a positive median f0 and range factor, slower > -1")
    snd = parselmouth.Sound(np.asarray(x, dtype=float), sampling_frequency=sr)
    run(f"random_initializeWithSeedUnsafelyButPredictably ({int(praat_seed)})")
    try:
        return _manipulate(snd, median_f0, shift_st, range_factor, slower) * 10 ** (gain_db / 20)
    finally:
        run("random_initializeSafelyAndUnpredictably ()")


def _manipulate(snd, median_f0, shift_st, range_factor, slower) -> np.ndarray:
    from parselmouth.praat import call

    manip = call(snd, "To Manipulation", 0.01, PITCH_FLOOR, PITCH_CEILING)
    if shift_st != 0.0 or range_factor != 1.0:
        tier = call(manip, "Extract pitch tier")
        call(tier, "Formula", f"{median_f0!r} * 2 ^ ((log2(self / {median_f0!r})) * {range_factor!r}"
                              f" + {shift_st!r} / 12)")
        call([tier, manip], "Replace pitch tier")
    if slower != 0.0:
        dur = call(manip, "Extract duration tier")
        call(dur, "Add point", 0.0, 1.0 + slower)
        call([dur, manip], "Replace duration tier")
    return call(manip, "Get resynthesis (overlap-add)").values[0]


def _to_sr(x, sr) -> np.ndarray:
    from math import gcd

    from scipy.signal import resample_poly
    if sr == SR:
        return x
    g = gcd(SR, sr)
    return resample_poly(x, SR // g, sr // g)


def draw_bid(rng) -> dict:
    """One attentional manipulation drawn uniformly from :data:`BID_RANGES`."""
    return {k: round(float(rng.uniform(lo, hi)), 4) for k, (lo, hi) in BID_RANGES.items()}


def speaker_medians(selection: dict) -> dict:
    """Median f0 (Hz, Praat AC) over all selected utterances of each speaker."""
    f0s: dict[str, list] = {}
    for it in selection["utterances"]:
        f0 = _praat_pitch(*read_source(it["source"], it["start"], it["end"]))
        f0s.setdefault(it["speaker"], []).append(f0[f0 > 0])
    return {s: float(np.median(np.concatenate(v))) for s, v in f0s.items()}


def _write_float_wav(path: Path, x: np.ndarray) -> None:
    from scipy.io import wavfile
    with atomic_path(path, suffix=".wav") as tmp:
        wavfile.write(tmp, SR, x.astype(np.float32))


def build(out, selection: dict | None = None, seed: int = SEED) -> dict:
    """Write the corpus folder ``out`` (WAVs and ``manifest.json``, see module docstring); its manifest."""
    selection = load_selection() if selection is None else selection
    out = Path(out)
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    medians = speaker_medians(selection)
    files = []
    for k, it in enumerate(selection["utterances"]):
        x, sr = read_source(it["source"], it["start"], it["end"])
        bid = draw_bid(np.random.default_rng([seed, k]))
        for label, params in (("neutral", {}), ("attentional", bid)):
            y = _to_sr(resynthesize(x, sr, medians[it["speaker"]], **params, praat_seed=seed + k), sr)
            rel = f"{it['speaker']}/{it['id']}_{label[0]}.wav"
            (tmp / it["speaker"]).mkdir(parents=True, exist_ok=True)
            _write_float_wav(tmp / rel, y)
            files.append({"file": rel, "id": it["id"], "label": label, "speaker": it["speaker"],
                          "language": it["language"], "sex": it["sex"], "role": it["role"], "split": it["split"],
                          "source_set": it["source_set"], "condition": it["condition"],
                          **{k: it[k] for k in ("speaker_source", "language_source", "sex_source")},
                          "source": it["source"], "start": it["start"], "end": it["end"],
                          "source_rate": sr, "rate": SR, "duration": round(y.size / SR, 3),
                          "speaker_median_f0": round(medians[it["speaker"]], 2),
                          "manipulation": params or {"identity": True}})
    manifest = {"format": "cuebench-real-speech-1", "seed": seed, "rate": SR, "sample_format": "float32 mono WAV",
                "bid_ranges": BID_RANGES, "files": files}
    write_json(manifest, tmp / "manifest.json")
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return manifest


# ----------------------------------------------------------------------------- derived data

def _inputs() -> dict:
    return {"selection_sha256": file_digest(selection_path()), "seed": SEED, "bid_ranges": BID_RANGES,
            "code_sha256": source_digest(["sim/teacher/real_corpus.py"])}


def _check(path: Path) -> None:
    import json
    m = json.loads((Path(path) / "manifest.json").read_text())
    missing = [f["file"] for f in m["files"] if not (Path(path) / f["file"]).is_file()]
    if missing:
        raise CuebenchError(f"{len(missing)} corpus files missing (first {missing[0]})")


REAL_CORPUS = Derived("real_speech", "real_speech", build=lambda p: build(p), inputs=_inputs, check=_check,
                      expected_s=20,
                      description="recorded speakers (Asterisk prompts, codec2 examples, Fish Fillets NG dialog), "
                                  "neutral and PSOLA attentional twins, 16 kHz float WAV")


def ensure_corpus(path=None, force: bool = False) -> Path:
    """The corpus folder (built first when missing or stale)."""
    return ensure(REAL_CORPUS, path, force=force)


def manifest(path=None) -> dict:
    """The built corpus's manifest (building it first when needed); file paths made absolute."""
    import json
    root = ensure_corpus(path)
    m = json.loads((root / "manifest.json").read_text())
    for f in m["files"]:
        f["path"] = str(root / f["file"])
    return m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cuebench.sim.teacher.real_corpus", description=__doc__.split("\n")[0])
    ap.add_argument("--select", action="store_true", help="rewrite raw/real_speech/selection.json")
    ap.add_argument("--build", action="store_true", help="build the corpus under processed/")
    args = ap.parse_args(argv)
    try:
        if args.select:
            sel = select()
            write_json(sel, selection_path())
            print(f"{selection_path()}: {len(sel['utterances'])} utterances", file=sys.stderr)
        if args.build:
            print(ensure_corpus())
    except CuebenchError as exc:
        print(f"cuebench: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

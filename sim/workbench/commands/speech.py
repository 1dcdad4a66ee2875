"""``cuebench speech``: p^S of Eq. 2 for one recording, as CSV and as Fig. 7's speech rows.

Input conversions (documented, never a crash): several channels are mixed
down to mono, other sampling rates are resampled to 16 kHz, integer PCM is
scaled to [-1, 1]. Missing, unreadable, empty, silent or too short files are
refused with one line on stderr (exit status 2). Outputs are written atomically.
"""
from __future__ import annotations

from pathlib import Path

from cuebench.sim.workbench.commands._limits import AUDIO, add_limit_options, limits_from_args

NAME = "speech"
HELP = "speech attention p^S (Table III, Eq. 2) of a WAV file: CSV and Fig. 7 plot"


def configure(parser) -> None:
    parser.add_argument("wav", type=Path, metavar="FILE.wav", help="recording to analyse")
    parser.add_argument("--model", type=Path, default=None, metavar="FILE",
                        help="detector file (default: data/processed/speech_detector.npz, the real-voice "
                             "detector, built when missing; data/processed/speech_detector_paper.npz is the "
                             "paper-structure one; train-speech writes others)")
    parser.add_argument("--enrol", type=Path, nargs="+", default=None, metavar="NEUTRAL.wav",
                        help="neutral recordings of the same speaker, the baseline of a speaker-normalised "
                             "detector (the default one); without it the baseline is estimated from the recording "
                             "itself as it goes")
    parser.add_argument("--csv", type=Path, default=None, metavar="OUT.csv",
                        help="write time, f0, energy, p_attention every 10 ms")
    parser.add_argument("--plot", type=Path, default=None, metavar="OUT.png",
                        help="write Fig. 7's rows: waveform, pitch, energy, p^S with the window W")
    add_limit_options(parser, AUDIO)


def run(args) -> int:
    import numpy as np
    from cuebench.models.cues.prosody import SpeechDetector, read_wav
    from cuebench.sim.teacher.detector import default_detector

    limits = limits_from_args(args)
    audio, sr = read_wav(args.wav, limits)
    det = SpeechDetector.load(args.model) if args.model else default_detector()
    if audio.size < 640:
        from cuebench.models.common.errors import CuebenchError
        raise CuebenchError(f"{args.wav}: too short ({audio.size / sr * 1e3:.0f} ms, need at least 40 ms)")
    reference = None
    if args.enrol:
        from cuebench.models.common.errors import CuebenchError
        from cuebench.models.cues.prosody import SpeakerReference, wav_features
        if det.norm != "speaker":
            raise CuebenchError("--enrol needs a speaker-normalised detector (the default one, without "
                                "--model); this one normalises per utterance")
        reference = SpeakerReference.from_features(wav_features(args.enrol, det.method, limits))
    t, p, feats, _ = det.attention(audio, sr, return_features=True, reference=reference)
    if args.csv:
        write_csv(args.csv, t, feats.f0, feats.energy, p)
    if args.plot:
        plot(args.plot, audio, sr, t, feats, p, det.window, title=args.wav.name)
    high = t[p > 0.5]
    print(f"{args.wav}: {audio.size / sr:.2f} s, {t.size} steps, {feats.voiced.mean():.0%} voiced, "
          f"max p_attention {p.max():.2f}" + (f" at {t[np.argmax(p)]:.2f} s" if t.size else "")
          + f", {high.size * 0.01:.2f} s above 0.5")
    return 0


def write_csv(path, t, f0, energy, p) -> Path:
    import numpy as np
    from cuebench.models.common.io import atomic_path

    table = np.column_stack([t, f0, energy, p])
    with atomic_path(path, suffix=".csv") as tmp:
        np.savetxt(tmp, table, delimiter=",", header="time,f0,energy,p_attention", comments="",
                   fmt=["%.3f", "%.2f", "%.2f", "%.6f"])
    return Path(path)


def plot(path, audio, sr, t, feats, p, window, title=""):
    """Fig. 7's speech rows: waveform, pitch (voiced frames), energy, p^S and the window at its peak."""
    import matplotlib
    import numpy as np
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cuebench.models.common.io import atomic_path

    fig, ax = plt.subplots(4, 1, figsize=(8, 7), sharex=True)
    ta = np.arange(audio.size) / sr
    ax[0].plot(ta, audio, lw=0.4, color="k")
    ax[0].set_ylabel("signal")
    f0 = np.where(feats.voiced, feats.f0, np.nan)
    ax[1].plot(t, f0, ".", ms=2, color="C0")
    ax[1].set_ylabel("pitch (Hz)")
    ax[2].plot(t, feats.energy, lw=0.8, color="C1")
    ax[2].set_ylabel("energy (dB)")
    ax[3].plot(t, p, lw=1.0, color="C3")
    ax[3].set_ylim(-0.05, 1.05)
    ax[3].set_ylabel("$p^S$")
    ax[3].set_xlabel("t (s)")
    if t.size:
        j = int(np.argmax(p))
        for a in ax:  # the window W ending at the most attentional step (dashed, as in Fig. 7)
            a.axvline(max(0.0, t[j] - window), ls="--", lw=0.8, color="0.4")
            a.axvline(t[j], ls="--", lw=0.8, color="0.4")
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)

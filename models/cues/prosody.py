"""Speech attention from prosody: Table III and Eq. 2 of Calinon & Billard.

Two 3-state HMMs with 2-D Gaussian outputs (``lambda^A``, ``lambda^N``; hmmlearn) are trained on
the pitch and energy of attentional and neutral utterances; every 10 ms the last ``W = 0.5`` s of
features are scored under both and ``p^S = expit(log L^A - log L^N)`` (Eq. 2), optionally
Platt-calibrated. Pitch from Praat (Parselmouth) or Sun's SHR (:mod:`cuebench.models.cues.shr`);
unvoiced frames are masked. :class:`StreamingDetector` runs the online phase on audio chunks with
Rabiner's scaled forward procedure (Rabiner, Proc. IEEE 77(2), 1989). Detector files are NPZ.
"""
from __future__ import annotations

import json
import zipfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import expit

from ..common.checks import as_float_array, check_probability
from ..common.errors import CuebenchError
from ..common.io import write_npz
from ..kernels import window_forward

SR = 16000                 # analysis rate (Hz); other rates are resampled
MIN_RATE = 4000            # lowest accepted input rate (Hz): telephone speech is 8 kHz
STEP = 0.010               # frame step (s)
HOP = 160                  # samples per step at SR
SEG = 640                  # 40 ms analysis frame at SR
T0 = SEG / 2 / SR          # centre of frame 0 (s)
METHODS = ("ac", "shs", "shr")
WINDOW = 0.5               # W of Table III (s)
LABELS = ("attentional", "neutral")
NORMS = ("utterance", "speaker")
PRIOR_FRAMES = 50          # voiced frames of weight of the prior spread in a running speaker estimate
_NEG = -1e100              # log(0) stand-in: keeps log-semiring sums finite


# --------------------------------------------------------------------------- audio

def as_audio(audio, sr, name: str = "audio", max_rate: int = 384000) -> tuple[np.ndarray, int]:
    """Validate a mono signal and bring it to 16 kHz float64.

    Parameters
    ----------
    audio : array_like of shape (n,) or (n, channels)
        Samples; integer PCM is scaled to [-1, 1]; several channels are mixed
        down to mono by averaging (documented conversion).
    sr : int
        Its sampling rate in Hz (4 kHz .. ``max_rate``); other rates than 16 kHz are
        resampled (polyphase, scipy).
    name : str, default="audio"
        What the signal is, for error messages.
    max_rate : int, default=384000
        Highest sampling rate accepted (Hz).

    Returns
    -------
    audio : ndarray of shape (m,)
    sr : int
        Always :data:`SR`.
    """
    arr = np.asarray(audio)
    if np.issubdtype(arr.dtype, np.integer):
        info = np.iinfo(arr.dtype)
        arr = (arr.astype(float) - (info.max + info.min + 1) / 2) / (info.max + 1 - (info.max + info.min + 1) / 2)
    arr = as_float_array(arr, name, ndim=(1, 2))
    if arr.ndim == 2:
        arr = arr.mean(axis=1) if arr.shape[1] <= 8 else arr.mean(axis=0)
    try:
        sr_f = float(sr)
    except (TypeError, ValueError):
        raise CuebenchError(f"{name}: sampling rate must be a number, got {sr!r}") from None
    if not np.isfinite(sr_f) or sr_f != int(sr_f) or not MIN_RATE <= sr_f <= max_rate:
        raise CuebenchError(f"{name}: unsupported sampling rate {sr} Hz (need an integer rate in "
                            f"4-{max_rate / 1000:g} kHz)")
    sr = int(sr_f)
    if arr.size == 0:
        raise CuebenchError(f"{name}: empty signal")
    if sr != SR:
        from math import gcd

        from scipy.signal import resample_poly
        g = gcd(SR, sr)
        arr = resample_poly(arr, SR // g, sr // g)
    return arr, SR


def read_wav(path, limits=None) -> tuple[np.ndarray, int]:
    """Read a WAV file as 16 kHz mono float64 (see :func:`as_audio` for conversions).

    Its sampling rate and length are checked from the header against ``limits`` before the
    samples are read.

    Parameters
    ----------
    path : str or Path
    limits : Limits, optional
        Largest sizes accepted (:class:`cuebench.models.common.limits.Limits`); default the defaults.

    Returns
    -------
    audio : ndarray of shape (n_samples,)
        In [-1, 1], at 16 kHz.
    sr : int
        16000.

    Raises
    ------
    CuebenchError
        Missing, unreadable, empty, silent, oddly sampled or too long files.
    """
    from scipy.io import wavfile

    from ..common.limits import DEFAULT, check_audio_header

    limits = DEFAULT if limits is None else limits
    path = Path(path)
    if not path.is_file():
        raise CuebenchError(f"{path}: no such file")
    header = wav_header(path)
    if header is not None:
        if header[0] < MIN_RATE:   # before the length, which a rate near 0 would make look huge
            raise CuebenchError(f"{path}: unsupported sampling rate {header[0]} Hz (need at least {MIN_RATE} Hz)")
        check_audio_header(*header, str(path), limits)
    elif path.stat().st_size > UNCHECKED_WAV_BYTES:
        raise CuebenchError(f"{path}: unreadable WAV header (neither scipy nor the wave module can read its "
                            f"rate and length)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", wavfile.WavFileWarning)
            sr, data = wavfile.read(path)
    except Exception as exc:  # scipy raises ValueError/EOFError/... on corrupt files
        raise CuebenchError(f"{path}: unreadable WAV ({exc})") from None
    check_audio_header(int(sr), int(data.shape[0]), str(path), limits)
    audio, sr = as_audio(data, sr, name=str(path), max_rate=limits.sample_rate)
    if np.max(np.abs(audio)) < 1e-5:
        raise CuebenchError(f"{path}: silent recording (peak below -100 dBFS)")
    return audio, sr


#: A WAV file whose header neither reader can parse in place is loaded whole only up to this size
#: (its length is then checked after reading).
UNCHECKED_WAV_BYTES = 64 * 2 ** 20


def wav_header(path) -> tuple[int, int] | None:
    """``(sampling rate, frames)`` from a WAV file's header without reading its samples, or None.

    scipy maps the data chunk without reading it (1-, 2-, 4- and 8-byte samples, integer or
    float); the standard library's :mod:`wave` reads the header of other integer PCM files.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    header : tuple of (int, int) or None
        ``(sampling rate in Hz, frames)``, or None when neither reader understands the header.
    """
    import wave

    from scipy.io import wavfile

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sr, data = wavfile.read(path, mmap=True)
        frames = int(data.shape[0])
        del data
        return int(sr), frames
    except Exception:  # noqa: BLE001 - any failure: try the other reader
        pass
    try:
        with wave.open(str(path), "rb") as w:
            return int(w.getframerate()), int(w.getnframes())
    except Exception:  # noqa: BLE001 - wave raises wave.Error, EOFError, struct.error ...
        return None


# --------------------------------------------------------------------------- features

@dataclass(frozen=True)
class Features:
    """Frame features on the 10 ms grid.

    Parameters
    ----------
    times : ndarray of shape (m,)
        Frame centres (s).
    f0 : ndarray of shape (m,)
        Pitch in Hz, 0 where unvoiced.
    energy : ndarray of shape (m,)
        Praat intensity (dB).
    voiced : ndarray of shape (m,), bool
    """
    times: np.ndarray
    f0: np.ndarray
    energy: np.ndarray
    voiced: np.ndarray

    def __len__(self) -> int:
        return int(self.times.size)

    def normalised(self) -> np.ndarray:
        """Per-utterance normalised (semitones, dB) of every frame; references are the means over the voiced frames.

        Returns
        -------
        obs : ndarray of shape (m, 2)
            NaN pitch where unvoiced.

        Raises
        ------
        CuebenchError
            No voiced frame.
        """
        if not self.voiced.any():
            raise CuebenchError("no voiced frames in the utterance")
        st = np.full(self.f0.shape, np.nan)
        st[self.voiced] = 12 * np.log2(self.f0[self.voiced])
        st -= st[self.voiced].mean()
        e = self.energy - self.energy[self.voiced].mean()
        return np.column_stack([st, e])

    def observations(self, reference: "SpeakerReference | None" = None) -> np.ndarray:
        """The HMM's observation sequence: normalised voiced frames only.

        Parameters
        ----------
        reference : SpeakerReference, optional
            Speaker normalisation; default per-utterance (:meth:`normalised`).

        Returns
        -------
        obs : ndarray of shape (n_voiced, 2)
        """
        if reference is None:
            return self.normalised()[self.voiced]
        return reference.apply(self.f0, self.energy)[self.voiced]


@dataclass(frozen=True)
class SpeakerReference:
    """The neutral baseline of one speaker: pitch (semitones re 1 Hz) and energy (dB) centre and spread.

    Speaker normalisation maps a frame to ``((st - pitch_st) / pitch_scale, (e - energy_db) /
    energy_scale)``: a raised, wider pitch or a louder voice stays visible (unlike per-utterance
    normalisation, which subtracts the utterance's own level), while a low male voice and a high
    female one, a quiet and a loud recording, share one scale.

    Parameters
    ----------
    pitch_st : float
        Mean pitch (semitones re 1 Hz).
    pitch_scale : float
        Its spread, > 0.
    energy_db : float
        Mean energy (dB).
    energy_scale : float
        Its spread, > 0.
    """
    pitch_st: float
    pitch_scale: float
    energy_db: float
    energy_scale: float

    def __post_init__(self):
        vals = (self.pitch_st, self.pitch_scale, self.energy_db, self.energy_scale)
        if not all(np.isfinite(v) for v in vals) or self.pitch_scale <= 0 or self.energy_scale <= 0:
            raise CuebenchError(f"speaker reference: need finite values and positive scales, got {vals}")

    @classmethod
    def from_features(cls, features, min_scale: float = 0.1) -> "SpeakerReference":
        """Mean and standard deviation over the voiced frames of some (enrolment) utterances.

        Parameters
        ----------
        features : iterable of Features
            Together at least 10 voiced frames.
        min_scale : float, default=0.1
            Floor of both spreads.

        Returns
        -------
        reference : SpeakerReference
        """
        feats = list(features)
        if not feats or not all(isinstance(f, Features) for f in feats):
            raise CuebenchError("speaker reference: need a non-empty list of Features")
        v = [f.voiced for f in feats]
        st = np.concatenate([12 * np.log2(f.f0[m]) for f, m in zip(feats, v)])
        e = np.concatenate([f.energy[m] for f, m in zip(feats, v)])
        if st.size < 10:
            raise CuebenchError(f"speaker reference: {st.size} voiced frames, need at least 10")
        return cls(float(st.mean()), max(float(st.std()), min_scale), float(e.mean()), max(float(e.std()), min_scale))

    def apply(self, f0, energy_db) -> np.ndarray:
        """Speaker-normalised (pitch, energy) of frames.

        Parameters
        ----------
        f0 : array-like of shape (m,)
            Pitch (Hz), 0 where unvoiced.
        energy_db : array-like of shape (m,)

        Returns
        -------
        obs : ndarray of shape (m, 2)
            NaN pitch where unvoiced.
        """
        f0 = np.asarray(f0, dtype=float)
        voiced = f0 > 0
        st = np.where(voiced, 12 * np.log2(np.where(voiced, f0, 1.0)), np.nan)
        return np.column_stack([(st - self.pitch_st) / self.pitch_scale,
                                (np.asarray(energy_db, dtype=float) - self.energy_db) / self.energy_scale])

    def as_array(self) -> np.ndarray:
        """The four numbers in field order.

        Returns
        -------
        values : ndarray of shape (4,)
            ``(pitch_st, pitch_scale, energy_db, energy_scale)``.
        """
        return np.array([self.pitch_st, self.pitch_scale, self.energy_db, self.energy_scale])


def n_frames(n_samples: int) -> int:
    """Number of complete 40 ms frames on the 10 ms grid.

    Parameters
    ----------
    n_samples : int
        Samples at 16 kHz.

    Returns
    -------
    n : int
    """
    return max(0, (int(n_samples) - SEG) // HOP + 1)


def _check_method(method: str) -> str:
    if method not in METHODS:
        raise CuebenchError(f"pitch method must be one of {', '.join(METHODS)}; got {method!r}")
    return method


def pitch(audio, sr, method: str = "ac", start_time: float = 0.0, times=None) -> tuple[np.ndarray, np.ndarray]:
    """Pitch every 10 ms.

    Parameters
    ----------
    audio : array_like of shape (n,)
    sr : int
    method : {"ac", "shs", "shr"}
        Praat autocorrelation (floor 75 Hz, ceiling 600 Hz), Praat subharmonic
        summation (50-500 Hz, 1250 Hz ceiling), or Sun's SHR (50-500 Hz).
    start_time : float
        Time of the first sample (used by the streaming detector's buffers).
    times : array_like of shape (m,), optional
        Frame times to report (default: the grid frames inside the signal).

    Returns
    -------
    times : ndarray of shape (m,)
    f0 : ndarray of shape (m,)
        Hz, 0 where unvoiced.
    """
    _check_method(method)
    audio, sr = as_audio(audio, sr)
    if times is None:
        times = start_time + T0 + STEP * np.arange(n_frames(audio.size))
    times = np.asarray(times, dtype=float)
    if times.size == 0:
        return times, np.zeros(0)
    if method == "shr":
        from .shr import shr_pitch
        res = shr_pitch(audio, sr)
        src_t, src_f = start_time + res.times, res.f0
    else:
        import parselmouth
        snd = parselmouth.Sound(audio, sampling_frequency=sr, start_time=start_time)
        try:
            if method == "ac":
                p = snd.to_pitch_ac(time_step=STEP, pitch_floor=75.0, pitch_ceiling=600.0)
            else:
                p = snd.to_pitch_shs(time_step=STEP, minimum_pitch=50.0, maximum_frequency_component=1250.0,
                                     ceiling=500.0)
        except parselmouth.PraatError as exc:
            raise CuebenchError(f"Praat pitch failed: {exc}") from None
        src_t, src_f = np.asarray(p.xs()), p.selected_array["frequency"]
    if src_t.size == 0:
        return times, np.zeros(times.size)
    # nearest analysis frame (Praat centres frames in the signal, up to 5 ms off the grid)
    dt = src_t[1] - src_t[0] if src_t.size > 1 else STEP
    idx = np.rint((times - src_t[0]) / dt).astype(int)
    inside = (idx >= 0) & (idx < src_t.size)
    f0 = np.where(inside, src_f[np.clip(idx, 0, src_t.size - 1)], 0.0)
    return times, np.nan_to_num(f0)


def energy(audio, sr, start_time: float = 0.0, times=None) -> tuple[np.ndarray, np.ndarray]:
    """Praat intensity (dB, minimum pitch 100 Hz) at the 10 ms grid frames; edges held constant.

    A signal too short for Praat's window gets its RMS level everywhere; digital silence is floored
    at -50 dB.

    Parameters
    ----------
    audio : array_like of shape (n,)
    sr : int
    start_time : float, default=0.0
        Time of the first sample.
    times : array_like of shape (m,), optional
        Frame times to report (default: the grid frames inside the signal).

    Returns
    -------
    times : ndarray of shape (m,)
    energy : ndarray of shape (m,)
        dB.
    """
    import parselmouth

    audio, sr = as_audio(audio, sr)
    if times is None:
        times = start_time + T0 + STEP * np.arange(n_frames(audio.size))
    times = np.asarray(times, dtype=float)
    snd = parselmouth.Sound(audio, sampling_frequency=sr, start_time=start_time)
    try:
        inten = snd.to_intensity(minimum_pitch=100.0, time_step=STEP, subtract_mean=False)
        src_t, src_e = np.asarray(inten.xs()), inten.values[0]
    except parselmouth.PraatError:
        src_t, src_e = np.zeros(0), np.zeros(0)
    if src_t.size == 0:  # too short for Praat's window: RMS of the whole signal
        rms = np.sqrt(np.mean(audio ** 2)) + 1e-10
        return times, np.full(times.size, 20 * np.log10(rms / 2e-5))
    src_e = np.maximum(src_e, -50.0)  # digital silence gives -300 dB; floor it
    return times, np.interp(times, src_t, src_e)


def extract(audio, sr, method: str = "ac") -> Features:
    """Pitch and energy of a whole signal on the 10 ms grid.

    Parameters
    ----------
    audio : array_like of shape (n,) or (n, channels)
    sr : int
    method : {"ac", "shs", "shr"}

    Returns
    -------
    Features
    """
    _check_method(method)
    audio, sr = as_audio(audio, sr)
    if audio.size < SEG:
        raise CuebenchError(f"audio too short: {audio.size / sr * 1e3:.0f} ms, need at least {SEG / SR * 1e3:.0f} ms")
    t, f0 = pitch(audio, sr, method)
    _, e = energy(audio, sr, times=t)
    return Features(times=t, f0=f0, energy=e, voiced=f0 > 0)


# --------------------------------------------------------------------------- HMMs

def _hmm(n_states: int, random_state: int, n_iter: int = 100):
    from .gaussian_hmm import factored_class
    # "scaling": Rabiner's scaled forward-backward, the same fit as "log" (to rounding) in a third of the time;
    # the factored class is hmmlearn's GaussianHMM with one Cholesky factor per state and EM iteration
    return factored_class()(n_components=n_states, covariance_type="full", n_iter=n_iter, tol=1e-2,
                            random_state=random_state, min_covar=1e-3, implementation="scaling")


def fit_hmm(sequences, n_states: int = 3, random_state: int = 0, n_iter: int = 100):
    """Baum-Welch fit of one full-covariance GaussianHMM on observation sequences (hmmlearn).

    Parameters
    ----------
    sequences : sequence of array-like of shape (n_i, 2)
        Together at least ``10 * n_states`` frames (empty sequences are dropped).
    n_states : int, default=3
    random_state : int, default=0
    n_iter : int, default=100

    Returns
    -------
    hmm : FactoredGaussianHMM
        A ``hmmlearn.hmm.GaussianHMM`` subclass (:mod:`cuebench.models.cues.gaussian_hmm`).
    """
    seqs = [as_float_array(s, "observation sequence", shape=(None, 2)) for s in sequences]
    seqs = [s for s in seqs if len(s) > 0]
    total = sum(len(s) for s in seqs)
    if not seqs or total < 10 * n_states:
        raise CuebenchError(f"too few voiced frames to train a {n_states}-state HMM ({total}, need {10 * n_states})")
    model = _hmm(n_states, random_state, n_iter)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # hmmlearn warns on non-monotone EM steps near convergence
        model.fit(np.concatenate(seqs), lengths=[len(s) for s in seqs])
    return model


class SpeechDetector:
    """The pair of HMMs of Table III and Eq. 2.

    Parameters
    ----------
    startprob : ndarray of shape (2, K)
    transmat : ndarray of shape (2, K, K)
    means : ndarray of shape (2, K, 2)
    covars : ndarray of shape (2, K, 2, 2)
        Model 0 is attentional, model 1 neutral.
    method : {"ac", "shs", "shr"}
        Pitch method the models were trained with (features must match).
    window : float
        W of Table III in seconds.
    min_voiced : int
        Windows with fewer voiced frames give ``silent_p``.
    silent_p : float
    norm : {"utterance", "speaker"}
        Feature normalisation the models were trained with: relative to the
        running mean of the utterance (the paper-structure baseline), or
        z-scores relative to the speaker's neutral baseline
        (:class:`SpeakerReference`, from an enrolment or, when streaming
        without one, a causal running estimate).
    calibration : (float, float)
        ``(a, b)`` of ``p^S = expit(a (log L^A - log L^N) + b)``; ``(1, 0)`` is Eq. 2.
    prior_scale : (float, float)
        Pitch and energy spreads a running speaker estimate starts from
        (shrunk towards them over the first :data:`PRIOR_FRAMES` voiced frames).
    """

    def __init__(self, startprob, transmat, means, covars, method: str = "ac", window: float = WINDOW,
                 min_voiced: int = 3, silent_p: float = 0.0, norm: str = "utterance", calibration=(1.0, 0.0),
                 prior_scale=(1.0, 1.0)):
        self.startprob = as_float_array(startprob, "startprob", ndim=2)
        k = self.startprob.shape[1]
        if self.startprob.shape[0] != 2:
            raise CuebenchError(f"startprob: expected 2 models, got shape {self.startprob.shape}")
        self.transmat = as_float_array(transmat, "transmat", shape=(2, k, k))
        self.means = as_float_array(means, "means", shape=(2, k, 2))
        self.covars = as_float_array(covars, "covars", shape=(2, k, 2, 2))
        try:
            self._chol = np.linalg.cholesky(self.covars)
        except np.linalg.LinAlgError:
            raise CuebenchError("covars: covariance matrices must be positive definite") from None
        for name, arr in (("startprob", self.startprob), ("transmat", self.transmat)):
            if arr.min() < 0 or not np.allclose(arr.sum(-1), 1.0, atol=1e-6):
                raise CuebenchError(f"{name}: rows must be probability distributions")
        self.method = _check_method(method)
        if not STEP <= window <= 10.0:
            raise CuebenchError(f"window must lie in [{STEP}, 10] s, got {window}")
        self.window = float(window)
        self.min_voiced = int(min_voiced)
        if self.min_voiced < 1:
            raise CuebenchError(f"min_voiced must be at least 1, got {min_voiced}")
        self.silent_p = float(check_probability(silent_p, "silent_p"))
        if norm not in NORMS:
            raise CuebenchError(f"norm must be one of {', '.join(NORMS)}; got {norm!r}")
        self.norm = norm
        self.calibration = tuple(float(v) for v in as_float_array(calibration, "calibration", shape=(2,)))
        if self.calibration[0] <= 0:
            raise CuebenchError(f"calibration: the slope must be positive, got {self.calibration[0]}")
        self.prior_scale = tuple(float(v) for v in as_float_array(prior_scale, "prior_scale", shape=(2,)))
        if min(self.prior_scale) <= 0:
            raise CuebenchError(f"prior_scale: spreads must be positive, got {self.prior_scale}")
        self.n_states = k
        self._hmms = None
        with np.errstate(divide="ignore"):
            self._logpi = np.maximum(np.log(self.startprob), _NEG)
            self._logA = np.maximum(np.log(self.transmat), _NEG)
        self._logdet = 2 * np.log(np.diagonal(self._chol, axis1=-2, axis2=-1)).sum(-1)  # (2, K)

    # ---- construction, files
    @classmethod
    def fit(cls, attentional, neutral, n_states: int = 3, random_state: int = 0, method: str = "ac",
            n_iter: int = 100, **kwargs) -> "SpeechDetector":
        """Train both HMMs (Baum-Welch) on attentional and neutral utterances (Table III, offline phase).

        Parameters
        ----------
        attentional, neutral : sequence of Features or of ndarray of shape (n_i, 2)
            Utterances, or their observation sequences.
        n_states : int, default=3
        random_state : int, default=0
        method : {"ac", "shs", "shr"}, default="ac"
            Pitch method of the features.
        n_iter : int, default=100
            Baum-Welch iterations.
        **kwargs
            Further :class:`SpeechDetector` settings.

        Returns
        -------
        detector : SpeechDetector
        """
        models = []
        for label, items in zip(LABELS, (attentional, neutral)):
            if len(items) == 0:
                raise CuebenchError(f"no {label} utterances to train on")
            seqs = [it.observations() if isinstance(it, Features) else it for it in items]
            models.append(fit_hmm(seqs, n_states, random_state, n_iter))
        return cls.from_hmmlearn(*models, method=method, **kwargs)

    @classmethod
    def from_hmmlearn(cls, attentional, neutral, **kwargs) -> "SpeechDetector":
        """A detector from two fitted hmmlearn GaussianHMMs (full covariance, 2 features).

        Parameters
        ----------
        attentional, neutral : hmmlearn.hmm.GaussianHMM
        **kwargs
            Further :class:`SpeechDetector` settings.

        Returns
        -------
        detector : SpeechDetector
        """
        ms = (attentional, neutral)
        return cls(np.stack([m.startprob_ for m in ms]), np.stack([m.transmat_ for m in ms]),
                   np.stack([m.means_ for m in ms]), np.stack([m.covars_ for m in ms]), **kwargs)

    def to_hmmlearn(self, which: int):
        """hmmlearn GaussianHMM with the parameters of one model.

        Parameters
        ----------
        which : {0, 1}
            0 attentional, 1 neutral.

        Returns
        -------
        hmm : FactoredGaussianHMM
        """
        m = _hmm(self.n_states, 0)
        m.n_features = 2
        m.startprob_ = self.startprob[which].copy()
        m.transmat_ = self.transmat[which].copy()
        m.means_ = self.means[which].copy()
        m.covars_ = self.covars[which].copy()
        return m

    def with_calibration(self, calibration) -> "SpeechDetector":
        """The same HMMs with another calibration of the window log-likelihood ratio.

        Parameters
        ----------
        calibration : (float, float)
            ``(a, b)``, ``a > 0``.

        Returns
        -------
        detector : SpeechDetector
        """
        return type(self)(**self._arrays(), **{**self._meta_kwargs(), "calibration": calibration})

    def _arrays(self) -> dict:
        return dict(startprob=self.startprob, transmat=self.transmat, means=self.means, covars=self.covars)

    def _meta_kwargs(self) -> dict:
        return dict(method=self.method, window=self.window, min_voiced=self.min_voiced, silent_p=self.silent_p,
                    norm=self.norm, calibration=list(self.calibration), prior_scale=list(self.prior_scale))

    def save(self, path, **extra) -> Path:
        """Write the detector as an NPZ of plain arrays, atomically.

        Parameters
        ----------
        path : str or Path
        **extra
            JSON-ready metadata stored beside the settings (:meth:`load_meta` reads it).

        Returns
        -------
        path : Path
        """
        meta = {**self._meta_kwargs(), "labels": list(LABELS), "format": "cuebench-speech-detector-2", **extra}
        return write_npz(path, **self._arrays(), meta=np.array(json.dumps(meta)))

    @classmethod
    def load(cls, path) -> "SpeechDetector":
        """Read a detector written by :meth:`save` (``allow_pickle=False``: loading runs no code).

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        detector : SpeechDetector

        Raises
        ------
        CuebenchError
            Missing file, not a detector NPZ, corrupt metadata or invalid settings.
        """
        path = Path(path)
        if not path.is_file():
            raise CuebenchError(f"{path}: no such detector file")
        with open(path, "rb") as fh:   # numpy would call any other file "pickled data"
            if fh.read(4) != b"PK\x03\x04":
                raise CuebenchError(f"{path}: not a speech detector file (not an NPZ archive)")
        try:
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:   # closed even if not a zip
                arrays = {k: z[k] for k in ("startprob", "transmat", "means", "covars", "meta")}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise CuebenchError(f"{path}: not a speech detector file ({exc})") from None
        try:
            meta = json.loads(str(arrays.pop("meta")))
        except json.JSONDecodeError:
            raise CuebenchError(f"{path}: corrupt detector metadata") from None
        if not isinstance(meta, dict):
            raise CuebenchError(f"{path}: corrupt detector metadata (not a JSON object)")
        try:
            return cls(**arrays, method=meta.get("method", "ac"), window=meta.get("window", WINDOW),
                       min_voiced=meta.get("min_voiced", 3), silent_p=meta.get("silent_p", 0.0),
                       norm=meta.get("norm", "utterance"), calibration=meta.get("calibration", (1.0, 0.0)),
                       prior_scale=meta.get("prior_scale", (1.0, 1.0)))
        except (TypeError, ValueError, OverflowError) as exc:   # settings of the wrong type
            raise CuebenchError(f"{path}: invalid detector settings ({exc})") from None

    @staticmethod
    def load_meta(path) -> dict:
        """The JSON metadata of a detector file (including what :meth:`save` got as ``extra``).

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        meta : dict
        """
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                return json.loads(str(z["meta"]))
        except (OSError, ValueError, KeyError, EOFError, json.JSONDecodeError, zipfile.BadZipFile) as exc:
            raise CuebenchError(f"{path}: not a speech detector file ({exc})") from None

    # ---- scoring
    def emission_loglik(self, obs) -> np.ndarray:
        """``log N(y_t; mu_hk, Sigma_hk)`` for every frame, model and state.

        Parameters
        ----------
        obs : array-like of shape (n, 2)

        Returns
        -------
        loglik : ndarray of shape (n, 2, K)
        """
        obs = np.asarray(obs, dtype=float)
        d = obs[:, None, None, :] - self.means[None]  # (n, 2, K, 2)
        # solve L z = d for the 2x2 lower-triangular factors, written out (no per-frame solves)
        L = self._chol
        z0 = d[..., 0] / L[None, :, :, 0, 0]
        z1 = (d[..., 1] - L[None, :, :, 1, 0] * z0) / L[None, :, :, 1, 1]
        return -0.5 * (z0 ** 2 + z1 ** 2 + self._logdet[None] + 2 * np.log(2 * np.pi))

    def log_likelihood(self, obs) -> np.ndarray:
        """``log L^A`` and ``log L^N`` of one whole observation sequence (hmmlearn's forward pass).

        Parameters
        ----------
        obs : array-like of shape (n, 2)
            At least one frame.

        Returns
        -------
        loglik : ndarray of shape (2,)
        """
        obs = as_float_array(obs, "observations", shape=(None, 2), min_rows=1)
        if self._hmms is None:
            self._hmms = (self.to_hmmlearn(0), self.to_hmmlearn(1))
        return np.array([m.score(obs) for m in self._hmms])

    def probability(self, llr) -> np.ndarray:
        """``p^S`` from window log-likelihood ratios (Eq. 2 through the calibration).

        Parameters
        ----------
        llr : float or array-like
            ``log L^A - log L^N``.

        Returns
        -------
        p : ndarray of the shape of ``llr``
            ``expit(a llr + b)``.
        """
        a, b = self.calibration
        return expit(a * np.asarray(llr, dtype=float) + b)

    def score(self, features, reference: SpeakerReference | None = None) -> float:
        """``log L^A - log L^N`` of a whole utterance.

        Parameters
        ----------
        features : Features or array-like of shape (n, 2)
            An utterance, or its observation sequence.
        reference : SpeakerReference, optional
            Required for :class:`Features` with a speaker-normalised detector.

        Returns
        -------
        llr : float
        """
        if isinstance(features, Features):
            if self.norm == "speaker" and reference is None:
                raise CuebenchError("a speaker-normalised detector scores Features against a SpeakerReference")
            obs = features.observations(reference if self.norm == "speaker" else None)
        else:
            obs = features
        la, ln = self.log_likelihood(obs)
        return float(la - ln)

    def stream(self, sr: int = SR, **kwargs) -> "StreamingDetector":
        """A fresh :class:`StreamingDetector` using these models.

        Parameters
        ----------
        sr : int, default=16000
        **kwargs
            :class:`StreamingDetector` settings.

        Returns
        -------
        stream : StreamingDetector
        """
        return StreamingDetector(self, sr=sr, **kwargs)

    def attention(self, audio, sr, return_features: bool = False, reference: SpeakerReference | None = None,
                  running: tuple | None = None):
        """p^S every 10 ms for a whole recording (the streaming detector fed in one chunk).

        Parameters
        ----------
        audio : array_like of shape (n,) or (n, channels)
        sr : int
        reference : SpeakerReference, optional
            The speaker's enrolment baseline (speaker-normalised detectors; without
            one they estimate it causally from the recording).
        running : tuple, optional
            A running speaker estimate to continue from (:attr:`StreamingDetector.running_state`, or
            :func:`running_state_of` the speaker's earlier speech): the recording is heard by a listener
            who already knows the speaker.
        return_features : bool
            Also return the frame :class:`Features` and the normalised
            observations (m, 2) the HMMs saw (NaN pitch where unvoiced).

        Returns
        -------
        times : ndarray of shape (m,)
        p : ndarray of shape (m,)
        features : Features, optional
        observations : ndarray of shape (m, 2), optional
        """
        audio, sr = as_audio(audio, sr)
        det = self.stream(sr, reference=reference, running=running)
        det.push(audio)
        det.flush()
        t, p = det.times, det.p
        if return_features:
            return t, p, det.features, det.observations
        return t, p


def running_state_of(features) -> tuple:
    """The running speaker estimate after hearing some utterances.

    What :attr:`StreamingDetector.running_state` holds after streaming them one after another.

    Parameters
    ----------
    features : iterable of Features

    Returns
    -------
    count : int
        Voiced frames.
    sums : ndarray of shape (2,)
        Sums of their (semitone, dB) values.
    sums_sq : ndarray of shape (2,)
        Sums of squares.
    """
    feats = list(features)
    if not all(isinstance(f, Features) for f in feats):
        raise CuebenchError("running_state_of: need a list of Features")
    x = [np.column_stack([12 * np.log2(f.f0[f.voiced]), f.energy[f.voiced]]) for f in feats]
    x = np.concatenate(x) if x else np.zeros((0, 2))
    return int(x.shape[0]), x.sum(0), (x ** 2).sum(0)


def _frames(x, name: str) -> np.ndarray:
    """A chunk of frame values as a contiguous float64 (c,) array; finiteness is checked by the compiled
    kernel, so an array already of that kind costs no Python-level pass (the streaming hot path)."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.ndim == 1 and x.flags.c_contiguous:
        return x
    return np.ascontiguousarray(as_float_array(x, name, ndim=1))


class StreamingDetector:
    """Online recognition phase of Table III: p^S at every 10 ms step from the last W seconds.

    Parameters
    ----------
    detector : SpeechDetector
    sr : int
        Sampling rate of the chunks; must be 16 kHz (resample beforehand).
    context : float
        Seconds of past audio the pitch tracker sees before the first new
        frame of each chunk (0.3 s: streamed pitch then matches whole-file
        pitch on the narrations, see the tests).
    lookahead : int
        Frames held back until the pitch tracker has this much future (50 ms).
    reference : SpeakerReference, optional
        Fixed speaker baseline (an enrolment) for a speaker-normalised
        detector; without one, such a detector estimates it causally from the
        voiced frames heard so far (see :meth:`normalise`).
    running : tuple, optional
        :attr:`running_state` of an earlier stream of the same speaker (the
        estimate then continues from everything heard before).

    Attributes
    ----------
    times, p : ndarray of shape (m,)
        Every step emitted so far.
    features : Features
        Raw pitch/energy of the emitted frames.
    observations : ndarray of shape (m, 2)
        The normalised (semitone, dB) frames; NaN pitch where unvoiced.
    """

    def __init__(self, detector: SpeechDetector, sr: int = SR, context: float = 0.3, lookahead: int = 5,
                 reference: SpeakerReference | None = None, running: tuple | None = None):
        if int(sr) != SR:
            raise CuebenchError(f"streaming needs {SR} Hz chunks (got {sr} Hz); resample first")
        if reference is not None and detector.norm != "speaker":
            raise CuebenchError("a speaker reference needs a speaker-normalised detector (norm='speaker')")
        if reference is not None and not isinstance(reference, SpeakerReference):
            raise CuebenchError(f"reference must be a SpeakerReference, got {type(reference).__name__}")
        self.det = detector
        self.reference = reference
        self.B = max(1, int(round(detector.window / STEP)))  # frames per window (and per block)
        self.context = int(context * SR)
        self.lookahead = int(lookahead)
        k, k1 = detector.n_states, detector.n_states + 1
        self._A_aug = np.zeros((2, k1, k1))       # row 0: the start state (pi); rows 1..K: A
        self._A_aug[:, 0, 1:] = detector.startprob
        self._A_aug[:, 1:, 1:] = detector.transmat
        # row 0: scoring settings; then per model and state: mean, Cholesky factor (L00, L10, L11), log det
        L = detector._chol.reshape(2 * k, 2, 2)
        self._model = np.zeros((1 + 2 * k, 6))
        self._model[0, :4] = detector.min_voiced, detector.silent_p, *detector.calibration
        self._model[1:] = np.column_stack([detector.means.reshape(2 * k, 2), L[:, 0, 0], L[:, 1, 0], L[:, 1, 1],
                                           detector._logdet.reshape(2 * k)])
        self._reference = np.zeros(0) if reference is None else reference.as_array()
        self._prior = np.r_[PRIOR_FRAMES * np.square(detector.prior_scale), PRIOR_FRAMES]
        # audio buffer
        self._audio = np.zeros(0)
        self._audio_start = 0            # sample index of _audio[0]
        self._n_samples = 0
        self._next_frame = 0             # next grid frame to extract
        # running normalisation: count, sums and sums of squares of the voiced (semitone, dB) frames so far
        self._run = np.zeros(5)
        if running is not None:
            nv, s1, s2 = running
            self._run[:] = int(nv), *as_float_array(s1, "running sums", shape=(2,)), \
                *as_float_array(s2, "running sums of squares", shape=(2,))
        # window scorer state (see cuebench.models.kernels.window_forward.score_frames)
        B = self.B
        self._ints = np.zeros(3, dtype=np.int64)       # frames scored, previous block done, voiced in window
        self._block = np.zeros((B, 2, k1, k1))         # scaled M of the current block so far ...
        self._block_s = np.zeros((B, 2))               # ... their log scales
        self._block_v = np.zeros(B, dtype=bool)        # ... and voicing
        self._prefix = np.broadcast_to(np.eye(k1), (2, k1, k1)).copy()   # their product (scaled) ...
        self._prefix_s = np.zeros(2)                   # ... and its log scale
        self._suffix = np.zeros((B, 2, k1))            # row 0 of the previous block's suffixes
        self._suffix_s = np.zeros((B, 2))              # their log scales
        self._ring = np.zeros(B, dtype=np.int64)       # voicing of the last B frames
        self._out_t, self._out_p, self._out_f0, self._out_e, self._out_obs = [], [], [], [], []

    # ---- results
    @property
    def running_state(self) -> tuple:
        """``(count, sums (2,), sums of squares (2,))`` of the voiced (semitone, dB) frames so far: pass it
        as ``running`` to the stream of the same speaker's next utterance to carry the causal estimate over.
        """
        return int(self._run[0]), self._run[1:3].copy(), self._run[3:5].copy()

    @property
    def times(self) -> np.ndarray:
        """Times (s) of every step emitted so far, shape (m,)."""
        return np.concatenate(self._out_t) if self._out_t else np.zeros(0)

    @property
    def p(self) -> np.ndarray:
        """``p^S`` of every step emitted so far, shape (m,)."""
        return np.concatenate(self._out_p) if self._out_p else np.zeros(0)

    @property
    def observations(self) -> np.ndarray:
        """Normalised (semitone, dB) frames emitted so far, shape (m, 2); NaN pitch where unvoiced."""
        return np.concatenate(self._out_obs) if self._out_obs else np.zeros((0, 2))

    @property
    def features(self) -> Features:
        """Raw pitch and energy of the emitted frames, as :class:`Features`."""
        f0 = np.concatenate(self._out_f0) if self._out_f0 else np.zeros(0)
        e = np.concatenate(self._out_e) if self._out_e else np.zeros(0)
        return Features(times=self.times, f0=f0, energy=e, voiced=f0 > 0)

    # ---- audio in
    def push(self, chunk) -> tuple[np.ndarray, np.ndarray]:
        """Add audio samples and score the steps they complete.

        Parameters
        ----------
        chunk : array-like of shape (n,)
            16 kHz mono (float in [-1, 1] or int PCM).

        Returns
        -------
        times : ndarray of shape (c,)
        p : ndarray of shape (c,)
            The steps completed by this chunk (frames within ``lookahead`` of its end wait).
        """
        chunk = np.asarray(chunk)
        if chunk.size == 0:
            return np.zeros(0), np.zeros(0)
        chunk, _ = as_audio(chunk, SR, name="audio chunk")
        self._audio = np.concatenate([self._audio, chunk])
        self._n_samples += chunk.size
        return self._extract(final=False)

    def flush(self) -> tuple[np.ndarray, np.ndarray]:
        """Emit the frames held back for lookahead (end of the recording).

        Returns
        -------
        times : ndarray of shape (c,)
        p : ndarray of shape (c,)
        """
        return self._extract(final=True)

    def _extract(self, final: bool):
        last = n_frames(self._n_samples) - 1 - (0 if final else self.lookahead)
        if last < self._next_frame:
            return np.zeros(0), np.zeros(0)
        k = np.arange(self._next_frame, last + 1)
        times = T0 + STEP * k
        start = max(self._audio_start, self._next_frame * HOP - self.context)
        seg = self._audio[start - self._audio_start:]
        t0 = start / SR
        _, f0 = pitch(seg, SR, self.det.method, start_time=t0, times=times)
        _, e = energy(seg, SR, start_time=t0, times=times)
        self._next_frame = last + 1
        # drop audio no later call needs
        keep_from = max(0, self._next_frame * HOP - self.context)
        if keep_from > self._audio_start:
            self._audio = self._audio[keep_from - self._audio_start:]
            self._audio_start = keep_from
        return self.push_features(f0, e, times)

    # ---- features in
    def push_features(self, f0, energy_db, times=None) -> tuple[np.ndarray, np.ndarray]:
        """Add raw frames and score them; frames are normalised on arrival (:meth:`normalise`) and never revisited.

        Parameters
        ----------
        f0 : array-like of shape (c,)
            Pitch (Hz), 0 = unvoiced.
        energy_db : array-like of shape (c,)
        times : array-like of shape (c,), optional
            Frame times (default: the next steps of the 10 ms grid).

        Returns
        -------
        times : ndarray of shape (c,)
        p : ndarray of shape (c,)
        """
        f0, energy_db = _frames(f0, "f0"), _frames(energy_db, "energy")
        if energy_db.size != f0.size:
            raise CuebenchError(f"energy: expected shape ({f0.size},) like f0, got {energy_db.shape}")
        c = f0.size
        obs, p, loglik, grid_t = np.empty((c, 2)), np.empty(c), np.empty((c, 2)), np.empty(c)
        if not window_forward.push_frames(f0, energy_db, self._reference, self.det.norm == "speaker", self._prior,
                                          self._run, self._model, self._A_aug, self._ints, self._block,
                                          self._block_s, self._block_v, self._prefix, self._prefix_s, self._suffix,
                                          self._suffix_s, self._ring, T0, STEP, obs, p, loglik, grid_t):
            as_float_array(f0, "f0")                # raises, naming the input with NaN or inf values
            as_float_array(energy_db, "energy")
        times = grid_t if times is None else np.asarray(times, dtype=float)
        self._out_t.append(times)
        self._out_p.append(p)
        self._out_f0.append(f0)
        self._out_e.append(energy_db)
        self._out_obs.append(obs)
        return times, p

    def normalise(self, f0, energy_db, voiced) -> np.ndarray:
        """Observations of new frames, updating the running estimate. Called by :meth:`push_features`.

        Per-utterance mode subtracts the running means (semitones, dB); speaker mode uses the fixed
        reference, or without an enrolment also divides by the running standard deviations, shrunk
        towards the detector's ``prior_scale`` with the weight of :data:`PRIOR_FRAMES` voiced frames.

        Parameters
        ----------
        f0 : array-like of shape (c,)
        energy_db : array-like of shape (c,)
        voiced : array-like of shape (c,), bool

        Returns
        -------
        obs : ndarray of shape (c, 2)
        """
        f0 = np.ascontiguousarray(f0, dtype=float)
        energy_db = np.ascontiguousarray(energy_db, dtype=float)
        voiced = np.ascontiguousarray(voiced, dtype=bool)
        if f0.ndim != 1 or energy_db.shape != f0.shape or voiced.shape != f0.shape:
            raise CuebenchError(f"normalise: need f0, energy and voiced of one shape (c,), got {f0.shape}, "
                                f"{energy_db.shape}, {voiced.shape}")
        out = np.empty((f0.size, 2))
        window_forward.normalise_frames(f0, energy_db, voiced, self._reference, self.det.norm == "speaker",
                                        self._prior, self._run, out)
        return out

    # ---- normalised observations in: the incremental forward procedure
    def push_observations(self, obs, voiced=None, return_loglik: bool = False):
        """Score normalised frames.

        Parameters
        ----------
        obs : array_like of shape (c, 2)
            Normalised (semitone, dB) frames.
        voiced : array_like of shape (c,), bool, optional
            Mask; masked frames are skipped by the forward procedure.
        return_loglik : bool, default=False
            Also return the window log-likelihoods of both models
            (meaningless where the window holds no voiced frame).

        Returns
        -------
        p : ndarray of shape (c,)
            ``p^S`` of each new step.
        loglik : ndarray of shape (c, 2)
            Only with ``return_loglik``.
        """
        obs = np.ascontiguousarray(obs, dtype=float)
        if obs.ndim != 2 or obs.shape[1] != 2:
            raise CuebenchError(f"observations: expected shape (c, 2), got {obs.shape}")
        c = obs.shape[0]
        voiced = np.ones(c, dtype=bool) if voiced is None else np.ascontiguousarray(voiced, dtype=bool)
        if voiced.shape != (c,):
            raise CuebenchError(f"voiced: expected shape ({c},) like the observations, got {voiced.shape}")
        p, loglik = np.empty(c), np.empty((c, 2))
        window_forward.score_frames(obs, voiced, self._model, self._A_aug, self._ints, self._block, self._block_s,
                                    self._block_v, self._prefix, self._prefix_s, self._suffix, self._suffix_s,
                                    self._ring, p, loglik)
        return (p, loglik) if return_loglik else p


# --------------------------------------------------------------------------- calibration

def fit_calibration(llr, attentional, max_iter: int = 200) -> tuple[float, float]:
    """Platt scaling of window log-likelihood ratios: ``(a, b)`` of ``P(attentional) = expit(a llr + b)``.

    Maximum likelihood logistic regression on one feature with both classes
    weighted equally (sklearn, no penalty), so that ``p^S = 0.5`` is the
    balanced decision threshold whatever the number of windows per class
    (Platt, "Probabilistic outputs for support vector machines", 1999).

    Parameters
    ----------
    llr : array_like of shape (n,)
        Finite log L^A - log L^N of windows.
    attentional : array_like of shape (n,), bool
        Class of the utterance each window belongs to; both classes present.
    max_iter : int, default=200

    Returns
    -------
    a : float
        Slope, > 0.
    b : float
        Intercept.
    """
    from sklearn.linear_model import LogisticRegression

    x = as_float_array(llr, "llr", ndim=1)
    y = np.asarray(attentional, dtype=bool)
    if y.shape != x.shape:
        raise CuebenchError(f"attentional: expected shape {x.shape}, got {y.shape}")
    if y.all() or not y.any():
        raise CuebenchError("calibration needs windows of both classes")
    scale = max(float(np.std(x)), 1e-9)       # fit on a unit scale (well conditioned), map back
    lr = LogisticRegression(C=np.inf, class_weight="balanced", max_iter=max_iter)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)   # sklearn notes that C = inf means no penalty
        lr.fit((x / scale)[:, None], y)
    a, b = float(lr.coef_[0, 0]) / scale, float(lr.intercept_[0])
    if a <= 0:
        raise CuebenchError(f"calibration: the log-likelihood ratio does not increase with attention (slope {a:.3g})")
    return a, b


def reliability(p, attentional, n_bins: int = 10) -> dict:
    """Reliability diagram data: per bin of predicted p, its mean, the observed frequency and the count.

    Parameters
    ----------
    p : array-like of shape (n,)
        Predicted probabilities.
    attentional : array-like of shape (n,), bool
        Observed classes.
    n_bins : int, default=10

    Returns
    -------
    dict of ndarray
        ``edges`` (n_bins + 1,), ``mean_p``, ``frequency`` (NaN in empty bins), ``count`` (n_bins,);
        and ``ece``: the count-weighted mean |frequency - mean_p| (expected calibration error).
    """
    p = as_float_array(p, "p", ndim=1)
    y = np.asarray(attentional, dtype=float)
    if y.shape != p.shape:
        raise CuebenchError(f"attentional: expected shape {p.shape}, got {y.shape}")
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    b = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, n_bins - 1)
    count = np.bincount(b, minlength=n_bins)
    with np.errstate(invalid="ignore"):
        mean_p = np.bincount(b, weights=p, minlength=n_bins) / count
        freq = np.bincount(b, weights=y, minlength=n_bins) / count
    ok = count > 0
    ece = float(np.sum(count[ok] * np.abs(freq[ok] - mean_p[ok])) / max(count.sum(), 1))
    return {"edges": edges, "mean_p": mean_p, "frequency": freq, "count": count, "ece": ece}


# --------------------------------------------------------------------------- corpus & defaults

def wav_features(paths, method: str = "ac", limits=None) -> list[Features]:
    """Features of each WAV file (16 kHz mono after conversion).

    Parameters
    ----------
    paths : iterable of str or Path
    method : {"ac", "shs", "shr"}, default="ac"
    limits : Limits, optional
        Largest sizes accepted for each file (:func:`read_wav`).

    Returns
    -------
    features : list of Features

    Raises
    ------
    CuebenchError
        A file is unreadable, over a limit or has fewer than 3 voiced frames.
    """
    out = []
    for pth in paths:
        audio, sr = read_wav(pth, limits)
        f = extract(audio, sr, method)
        if f.voiced.sum() < 3:
            raise CuebenchError(f"{pth}: fewer than 3 voiced frames (is it speech?)")
        out.append(f)
    return out


def wav_files(directory) -> list[Path]:
    """Sorted ``*.wav`` files of a directory.

    Parameters
    ----------
    directory : str or Path

    Returns
    -------
    files : list of Path

    Raises
    ------
    CuebenchError
        Not a directory, or no WAV file in it.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise CuebenchError(f"{directory}: not a directory")
    files = sorted(p for p in directory.iterdir() if p.suffix.lower() == ".wav")
    if not files:
        raise CuebenchError(f"{directory}: no .wav files")
    return files


def train_detector(dir_attentional, dir_neutral, method: str = "ac", random_state: int = 0,
                   n_states: int = 3, limits=None) -> SpeechDetector:
    """Table III's offline phase on two folders of WAV utterances.

    Parameters
    ----------
    dir_attentional, dir_neutral : str or Path
        Folders of attentional and neutral utterances.
    method : {"ac", "shs", "shr"}, default="ac"
    random_state : int, default=0
    n_states : int, default=3
    limits : Limits, optional
        Largest sizes accepted for each file (:func:`read_wav`).

    Returns
    -------
    detector : SpeechDetector
    """
    att = wav_features(wav_files(dir_attentional), method, limits)
    neu = wav_features(wav_files(dir_neutral), method, limits)
    return SpeechDetector.fit(att, neu, n_states=n_states, random_state=random_state, method=method)

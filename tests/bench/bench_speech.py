"""Benchmarks of the speech cue (Table III, Eq. 2).

* Streaming detector: p^S at every 10 ms step from the last W = 0.5 s, fed in
  100 ms chunks (what a sound card delivers) and in one chunk, on the features
  of a 20 s narration, for the default detector (speaker-normalised,
  calibrated). Peer: hmmlearn ``GaussianHMM.score`` of both models on each
  window (the direct way to run Table III's online phase), over the same steps
  in the same run. The real-time factor is audio seconds / our seconds.
* The worst case (every frame voiced) for the default detector from raw frames
  (pitch Hz, energy dB: speaker normalisation by the causal running estimate,
  calibration) and for the paper-structure detector (per-utterance running
  mean, Eq. 2), side by side with the peer in one run; each note carries the
  machine's load average when it was measured (the machine is shared).
* The compiled kernel (numba) of the streaming detector: its first call in a
  fresh process compiles it (empty cache) or loads it from the on-disk cache;
  every timed loop runs after a warm-up call, and the notes state both times.
* End to end from audio (pitch + intensity on a trailing buffer + HMMs), no peer.
* Pitch extraction on 10 s of speech per method; Sun's SHR (ours, vectorized
  over frames) against Praat's subharmonic summation, its closest relative.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.special import expit
from threadpoolctl import threadpool_limits


def _best(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _load() -> str:
    return "load avg " + " ".join(f"{x:.1f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"


_FIRST_CALL = """
import time, numpy as np
from cuebench.models.cues.prosody import SpeechDetector
k = 3
det = SpeechDetector(np.full((2, k), 1 / k), np.full((2, k, k), 1 / k), np.zeros((2, k, 2)),
                     np.broadcast_to(np.eye(2), (2, k, 2, 2)), norm="speaker")
s = det.stream()
t0 = time.perf_counter()
s.push_features(np.full(10, 120.0), np.full(10, 60.0))
s.push_observations(np.zeros((10, 2)))
print(time.perf_counter() - t0)
"""


def _first_call_seconds() -> tuple[float, float]:
    """The streaming kernel's first calls in a fresh process: compiling (empty numba cache), then loading
    the cache that run wrote (a second process)."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = [float(subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, check=True, capture_output=True,
                                    text=True).stdout.split()[-1]) for _ in range(2)]
    return out[0], out[1]


def run() -> list[dict]:
    from cuebench.models.cues import prosody
    from cuebench.sim.teacher import detector
    from cuebench.sim.teacher.voice import narrate

    rows = []
    t_compile, t_cached = _first_call_seconds()
    jit_note = (f"timed after a warm-up call; the compiled kernel's first call in a fresh process takes "
                f"{t_compile:.1f} s to compile (once per machine: cached on disk) or {t_cached:.2f} s to load")
    with threadpool_limits(limits=1, user_api="blas"):
        det = detector.default_detector()
        audio, sr = narrate(5.0, 15.0, 20.0, rng=np.random.default_rng(0))
        secs = audio.size / sr
        _, _, feats, obs = det.attention(audio, sr, return_features=True)
        voiced = feats.voiced
        n = len(feats)

        det.stream().push_features(feats.f0[:10], feats.energy[:10])   # warm-up: compile or load the kernel
        det.stream().push_observations(obs[:10], voiced[:10])

        def ours(chunk):
            def go():
                s = det.stream()
                for i in range(0, n, chunk):
                    s.push_observations(obs[i:i + chunk], voiced[i:i + chunk])
            return go

        ma, mn = det.to_hmmlearn(0), det.to_hmmlearn(1)
        B = int(round(det.window / prosody.STEP))

        def peer():
            out = np.zeros(n)
            for t in range(n):
                w = slice(max(0, t - B + 1), t + 1)
                o = obs[w][voiced[w]]
                if len(o) >= det.min_voiced:
                    out[t] = expit(ma.score(o) - mn.score(o))
            return out

        t_peer = _best(peer, repeat=2)
        for chunk, label in ((10, "100 ms chunks"), (50, "0.5 s chunks"), (n, "one chunk")):
            t_ours = _best(ours(chunk), repeat=5)
            rows.append(dict(
                name=f"speech: streaming p^S, {label} ({secs:.0f} s of features)", ours_s=t_ours,
                peer="hmmlearn score per window (2 models)", peer_s=t_peer, ratio=t_peer / t_ours,
                goal="real-time factor >= 1000x",
                note=f"RTF {secs / t_ours:.0f}x (peer {secs / t_peer:.0f}x), {n} steps, W = {det.window} s; {_load()}"))

        # worst case: every frame voiced (no masked frame to skip), same number of steps
        all_v = np.ones(n, dtype=bool)
        obs_v = np.where(np.isnan(obs), 0.0, obs)
        f0_v = np.where(feats.f0 > 0, feats.f0, 120.0)
        paper = detector.paper_detector()

        def peer_voiced():
            for t in range(n):
                o = obs_v[max(0, t - B + 1): t + 1]
                expit(ma.score(o) - mn.score(o))

        def from_frames(d):
            def go():
                s = d.stream()
                for i in range(0, n, 10):
                    s.push_features(f0_v[i:i + 10], feats.energy[i:i + 10])
            return go

        def from_obs():
            s = det.stream()
            for i in range(0, n, 10):
                s.push_observations(obs_v[i:i + 10], all_v[i:i + 10])
        t_p = _best(peer_voiced, repeat=2)
        for label, fn in ((f"default detector (normalisation '{det.norm}', calibrated), HMMs only", from_obs),
                          (f"default detector (normalisation '{det.norm}', calibrated) from raw frames",
                           from_frames(det)),
                          (f"paper-structure detector (normalisation '{paper.norm}', Eq. 2) from raw frames",
                           from_frames(paper))):
            t_o = _best(fn, repeat=5)
            rows.append(dict(
                name=f"speech: streaming p^S, {label}, 100 ms chunks, every frame voiced ({secs:.0f} s)",
                ours_s=t_o, peer="hmmlearn score per window (2 models)", peer_s=t_p, ratio=t_p / t_o,
                goal="real-time factor >= 1000x",
                note=f"RTF {secs / t_o:.0f}x (peer {secs / t_p:.0f}x), worst case, "
                     f"{t_o / len(range(0, n, 10)) * 1e6:.0f} µs per chunk, {jit_note}; {_load()}"))

        def end_to_end():
            s = det.stream()
            for i in range(0, audio.size, 1600):
                s.push(audio[i:i + 1600])
            s.flush()
        t_e2e = _best(end_to_end, repeat=2)
        rows.append(dict(name=f"speech: streaming from audio, 100 ms chunks ({secs:.0f} s, Praat AC pitch)",
                         ours_s=t_e2e, peer=None, peer_s=None, ratio=None, goal="real time (RTF > 1)",
                         note=f"RTF {secs / t_e2e:.0f}x; pitch and intensity (Praat) on a 0.3 s trailing buffer per chunk dominate"))

        ten, _ = narrate(2.0, 7.0, 10.0, rng=np.random.default_rng(1))
        ten = ten.astype(float)
        times = {m: _best(lambda m=m: prosody.pitch(ten, sr, m), repeat=5) for m in prosody.METHODS}
        rows.append(dict(name="pitch 10 s: Praat autocorrelation (Parselmouth)", ours_s=times["ac"], peer=None,
                         peer_s=None, ratio=None, goal="-", note=f"{10 / times['ac']:.0f}x real time"))
        rows.append(dict(name="pitch 10 s: Praat subharmonic summation (Parselmouth)", ours_s=times["shs"],
                         peer=None, peer_s=None, ratio=None, goal="-", note=f"{10 / times['shs']:.0f}x real time"))
        rows.append(dict(name="pitch 10 s: Sun's SHR (ours, vectorized over frames)", ours_s=times["shr"],
                         peer="Praat SHS (C++)", peer_s=times["shs"], ratio=times["shs"] / times["shr"],
                         goal="same order as Praat", note=f"{10 / times['shr']:.0f}x real time"))
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)

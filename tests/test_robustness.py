"""cuebench.sim.loop.robustness: detectors with another window or corrupted pitch, cue summaries, study 07's design."""
from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.loop.robustness import (
    CONDITIONS,
    SAME_MOTION,
    SIZE_CONDITIONS,
    SIZE_DRAWS,
    SIZES,
    VARIANTS,
    NoisyProsodyDetector,
    contrast_table,
    cue_summary,
    design,
    settings,
    variant_detector,
    with_window,
)
from cuebench.sim.teacher.faults import CUE_FAULTS
from cuebench.sim.teacher.detector import default_detector
from cuebench.sim.teacher.voice import listened_state, narrate


@pytest.fixture(scope="module")
def det():
    return default_detector()


@pytest.fixture(scope="module")
def audio():
    return narrate(1.2, 3.0, 4.0, rng=np.random.default_rng(0))


def test_without_noise_equals_the_detector(det, audio):
    t, p = det.attention(*audio)
    t2, p2 = NoisyProsodyDetector(det, rng=0).attention(*audio)
    np.testing.assert_array_equal(t, t2)
    np.testing.assert_allclose(p2, p, rtol=0, atol=1e-12)
    # heard by a listener who knows the voice (as the teaching loop hears the narration): the same again
    heard = listened_state(None, det.method)
    _, p3 = det.attention(*audio, running=heard)
    noisy = NoisyProsodyDetector(det, rng=0)
    assert noisy.norm == det.norm
    np.testing.assert_allclose(noisy.attention(*audio, running=heard)[1], p3, rtol=0, atol=1e-12)


def test_corrupt_keeps_unvoiced_frames_and_makes_octave_errors(det):
    f0 = np.array([0.0, 100.0, 200.0, 0.0, 150.0] * 20)
    out = NoisyProsodyDetector(det, octave_rate=1.0, rng=1).corrupt(f0)
    assert np.all(out[f0 == 0] == 0)
    ratio = out[f0 > 0] / f0[f0 > 0]
    np.testing.assert_allclose(np.sort(np.unique(np.round(ratio, 12))), [0.5, 2.0])
    jit = NoisyProsodyDetector(det, pitch_sd=2.0, rng=2).corrupt(np.full(20000, 200.0))
    semis = 12 * np.log2(jit / 200.0)
    assert abs(semis.std() - 2.0) < 0.05 and abs(semis.mean()) < 0.05


def test_noise_changes_p_and_same_seed_same_p(det, audio):
    _, p = det.attention(*audio)
    _, a = NoisyProsodyDetector(det, pitch_sd=4.0, rng=3).attention(*audio)
    _, b = NoisyProsodyDetector(det, pitch_sd=4.0, rng=3).attention(*audio)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - p).max() > 0.1


def test_with_window_keeps_the_models(det, audio):
    w = with_window(det, 1.0)
    assert w.window == 1.0 and det.window == 0.5
    np.testing.assert_array_equal(w.means, det.means)
    _, p = with_window(det, det.window).attention(*audio)
    np.testing.assert_allclose(p, det.attention(*audio)[1], rtol=0, atol=1e-12)


def _toy_set():
    t = np.linspace(0, 8, 81)
    ps = np.where(np.abs(t - 2) <= 0.25, 1.0, 0.0)[None]
    pg = np.zeros((1, t.size, 2))
    pg[0, (t > 1.5) & (t <= 2.0), 0] = 0.8
    pg[0, (t > 5.5) & (t <= 6.0), 1] = 0.6
    return xr.Dataset({"p_speech": (("demo", "time"), ps), "p_gaze": (("demo", "time", "object"), pg),
                       "grasp_time": ("demo", [2.0]), "release_time": ("demo", [6.0])},
                      coords={"time": t, "object": ["cylinder", "cube"]})


def test_cue_summary_on_a_known_set():
    s = cue_summary(_toy_set())
    # p^S is 1 within 0.25 s of the grasp (no this/there times: grasp and release are used), 0 elsewhere
    near = np.abs(np.linspace(0, 8, 81)[:, None] - [2.0, 6.0]).min(1) <= 0.25
    assert s["pS_events"] == pytest.approx(np.where(np.abs(np.linspace(0, 8, 81) - 2) <= 0.25, 1, 0)[near].mean())
    assert s["pS_elsewhere"] == 0.0
    assert s["pG_attended"] == pytest.approx(0.7)


def test_bad_detector_settings(det):
    with pytest.raises(CuebenchError, match="pitch_sd"):
        NoisyProsodyDetector(det, pitch_sd=-1)
    with pytest.raises(CuebenchError, match="octave_rate"):
        NoisyProsodyDetector(det, octave_rate=1.5)


def test_the_study_design(det):
    assert set(CUE_FAULTS) - {"none"} <= set(VARIANTS) and CONDITIONS[0] == "none"
    assert all(s["n_sessions"] >= 10 for s in SIZES.values()) and SIZES["full"]["n_situations"] >= 10
    # none reads no cue: it is shared exactly where the motion is the same (every variant but sensor noise)
    assert sorted(set(VARIANTS) - set(SAME_MOTION)) == ["correct cues", "sensor noise x0.5", "sensor noise x2.5"]
    assert settings("swap-gaze")["cue_fault"] == "swap-gaze" and settings("sensor noise x2.5")["sensor_noise"] == 2.5
    assert variant_detector("correct cues") is None and variant_detector("shift") is None
    assert variant_detector("W = 0.2 s", det).window == 0.2
    noisy = variant_detector("octave errors 20%", det)
    assert noisy.octave_rate == 0.2 and noisy.window == det.window
    with pytest.raises(CuebenchError, match="robustness variant"):
        settings("W = 3 s")
    with pytest.raises(CuebenchError, match="size"):
        design("huge")
    # model (t) is in the full size only, on top of the small size's conditions, and the full fits draw more
    assert SIZE_CONDITIONS["small"] == CONDITIONS and SIZE_CONDITIONS["full"][:len(CONDITIONS)] == CONDITIONS
    assert "bayes-trust" in design("full")["conditions"] and "bayes-trust" not in design("small")["conditions"]
    assert SIZE_DRAWS["full"] > SIZE_DRAWS["small"]


def test_contrast_table_reads_each_variants_contrast_to_none():
    pop = lambda m: {"population": {"mean": m, "hdi94": [m - 0.1, m + 0.1]}}  # noqa: E731
    fit = {"conditions": {"shift | none": pop(0.5), "shift | bayes": pop(0.2)},
           "contrasts": [{"a": "shift | bayes", "b": "shift | none", "mean": -0.3, "hdi94": [-0.45, -0.15]}],
           "diagnostics": {"converged": True}}
    row = contrast_table({"naive": fit}).iloc[0].to_dict()
    assert row == {"teacher": "naive", "variant": "shift", "condition": "bayes", "success": 0.2, "none": 0.5,
                   "contrast": -0.3, "hdi_low": -0.45, "hdi_high": -0.15, "converged": True}

"""Annotating demonstration sets with gaze and speech cue traces (cuebench.sim.teacher.cues).

The narrator and detector here are test stand-ins (``_standin_narrate``,
``_StandinDetector``): an amplitude-modulated tone whose loud parts sit at the
stressed words, and an energy detector over the last 0.5 s. They check the
plumbing and the clocks; the real ``cuebench.sim.teacher.voice`` / ``cuebench.models.cues.prosody`` pair is
exercised by ``test_real_speech_pipeline`` when both are present.
"""
import importlib.util

import numpy as np
import pytest
from cuebench.models.cues import gaze
from cuebench.models.common.data import Recording, build_demo_set, load_demo_set, save_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.models.cues.fusion import joint_cue_of_set
from cuebench.sim.teacher import cues

CYL = np.array([0.25, -0.12, 0.03])
CUBE = np.array([0.28, 0.12, 0.02])
HEAD = np.array([0.85, 0.0, 0.45])


def _standin_teacher_recording(duration, shift, rng, t0=0.0, n=120):
    """Stand-in for cuebench.sim.teacher.demonstrator: looks at the cylinder until shortly after the grasp,
    at the cube until the release, then looks up (away from the table)."""
    t = t0 + np.linspace(0, duration, n)
    grasp, release = t0 + 0.35 * duration, t0 + 0.7 * duration
    cyl, cube = CYL + [shift, 0, 0], CUBE + [0, shift, 0]
    head = HEAD + rng.normal(0, 0.005, (n, 3))
    target = np.where((t < grasp + 0.1 * duration)[:, None], cyl, cube)
    look = target - head
    up = t > release + 0.1 * duration
    look[up] = [-0.3, 0.2, 0.8]
    s = np.linspace(0, 1, n)
    return Recording(t=t, hand=np.c_[s, s, s], joints=np.zeros((n, 4)), gripper=(t > grasp) & (t < release),
                     objects={"cylinder": (cyl, 0.0), "cube": (cube, 0.0)},
                     events={"grasp": grasp, "release": release},
                     traces={"head_position": head, "head_direction": look})


SR = 4000


def _standin_narrate(grasp_t, release_t, duration, voice=None, rng=None):
    """Tone at 150 Hz, quiet except around the two stressed words."""
    rng = np.random.default_rng(rng)
    t = np.arange(int(duration * SR)) / SR
    env = 0.05 + np.exp(-0.5 * ((t - grasp_t) / 0.1) ** 2) + np.exp(-0.5 * ((t - release_t) / 0.1) ** 2)
    return env * np.sin(2 * np.pi * 150 * t) + rng.normal(0, 0.01, t.size), SR


def _standin_narrate_err(grasp_t, release_t, duration, voice=None, rng=None, stress="correct"):
    if stress == "swap":          # stress where nothing happens: at 10% and 90% of the recording
        grasp_t, release_t = 0.1 * duration, 0.9 * duration
    return _standin_narrate(grasp_t, release_t, duration, voice, rng)


class _StandinDetector:
    """Mean energy of the last 0.5 s, every 10 ms, squashed into [0, 1]."""

    def attention(self, audio, sr):
        hop = sr // 100
        frames = audio[: audio.size // hop * hop].reshape(-1, hop)
        e = np.sqrt((frames ** 2).mean(axis=1))
        c = np.cumsum(np.r_[0.0, e])
        k = np.arange(1, e.size + 1)
        lo = np.maximum(0, k - 50)
        win = (c[k] - c[lo]) / (k - lo)
        return (k * hop) / sr, np.clip(win / 0.3, 0.0, 1.0)


@pytest.fixture(scope="module")
def demo_set():
    rng = np.random.default_rng(7)
    recs = [_standin_teacher_recording(d, s, rng, t0=t0)
            for d, s, t0 in [(6.0, 0.0, 0.0), (9.0, 0.03, 1.5), (7.5, -0.02, 0.0)]]
    return build_demo_set(recs, n_steps=160, duration=8.0)


@pytest.fixture(scope="module")
def annotated(demo_set):
    return cues.annotate(demo_set, detector=_StandinDetector(), narrate=_standin_narrate, seed=3)


def test_gaze_follows_the_attended_object(demo_set, annotated):
    p = annotated["p_gaze"]
    assert p.dims == ("demo", "time", "object") and list(p["object"].values) == ["cylinder", "cube"]
    np.testing.assert_allclose(p.sum("object"), 1.0, atol=1e-12)
    tt = annotated["time"].values
    for k in range(demo_set.sizes["demo"]):
        g, r = float(demo_set["grasp_time"][k]), float(demo_set["release_time"][k])
        before, between = tt < g, (tt > g + 0.1 * 8 + 0.1) & (tt < r)
        assert np.all(p.sel(object="cylinder").values[k, before] > 0.9)
        assert np.all(p.sel(object="cube").values[k, between] > 0.9)
        away = tt > r + 0.1 * 8 + 0.1
        np.testing.assert_array_equal(annotated["gaze_flag"].values[k, away], gaze.BEHIND)
        np.testing.assert_allclose(p.values[k, away], 0.5)
    zero = cues.annotate(demo_set, speech=False, on_degenerate="zero")
    flagged = annotated["gaze_flag"].values != gaze.ELLIPSE
    assert flagged.any()
    np.testing.assert_allclose(zero["p_gaze"].values[flagged], 0.0)
    np.testing.assert_allclose(zero["p_gaze"].values[~flagged], p.values[~flagged])


def test_speech_peaks_at_the_stressed_words_on_the_rescaled_axis(demo_set, annotated):
    ps = annotated["p_speech"].values
    tt = annotated["time"].values
    assert ps.shape == (3, 160) and ps.min() >= 0 and ps.max() <= 1
    for k in range(3):
        for ev in ("grasp_time", "release_time"):
            t_ev = float(demo_set[ev][k])
            near = np.abs(tt - t_ev) < 1.0
            far = np.abs(tt - t_ev) > 1.5
            # The trailing 0.5 s window peaks just after the word: within 0.6 s on the 8 s axis.
            t_peak = tt[near][np.argmax(ps[k, near])]
            assert 0.0 <= t_peak - t_ev <= 0.6 * 8 / float(demo_set["duration"][k]) + 0.06
            assert ps[k, near].max() > 3 * np.median(ps[k, far])


def test_same_seed_same_traces_and_netcdf_round_trip(demo_set, annotated, tmp_path):
    again = cues.annotate(demo_set, detector=_StandinDetector(), narrate=_standin_narrate, seed=3)
    np.testing.assert_array_equal(again["p_speech"].values, annotated["p_speech"].values)
    np.testing.assert_array_equal(again["p_gaze"].values, annotated["p_gaze"].values)
    other = cues.annotate(demo_set, detector=_StandinDetector(), narrate=_standin_narrate, seed=4)
    assert not np.array_equal(other["p_speech"].values, annotated["p_speech"].values)
    path = save_demo_set(annotated, tmp_path / "cues.nc")
    back = load_demo_set(path)
    np.testing.assert_array_equal(back["p_gaze"].values, annotated["p_gaze"].values)
    np.testing.assert_array_equal(back["gaze_flag"].values, annotated["gaze_flag"].values)
    joint = joint_cue_of_set(back)
    np.testing.assert_allclose(joint.sel(object="cube").values,
                               back["p_gaze"].sel(object="cube").mean("demo").values
                               * back["p_speech"].mean("demo").values)
    # Re-annotating replaces the traces instead of failing on existing ones.
    cues.annotate(back, speech=False)


def _noisy(ds, s, **kw):
    return cues.annotate(ds, speech=False, parameters={"gaze": {"angular_noise": s}}, **kw)


def test_gaze_angular_noise(demo_set, annotated):
    a = _noisy(demo_set, 0.02, seed=1)
    b = _noisy(demo_set, 0.02, seed=1)
    c = _noisy(demo_set, 0.4, seed=1)
    np.testing.assert_array_equal(a["p_gaze"].values, b["p_gaze"].values)
    clean = annotated["p_gaze"].values
    agree = lambda x: np.mean(np.argmax(x["p_gaze"].values, -1) == np.argmax(clean, -1))  # noqa: E731
    assert not np.array_equal(a["p_gaze"].values, clean)
    assert agree(a) > 0.95 and agree(c) < agree(a)
    assert "p_speech" not in a


def test_speech_fault_is_passed_to_the_narrator(demo_set, annotated):
    swapped = cues.annotate(demo_set, detector=_StandinDetector(), narrate=_standin_narrate_err,
                            cue_fault="swap-speech", seed=3)
    tt = annotated["time"].values
    g = float(demo_set["grasp_time"][0])
    near = np.abs(tt - g - 0.2) < 0.3
    assert swapped["p_speech"].values[0, near].mean() < 0.5 * annotated["p_speech"].values[0, near].mean()
    assert swapped.attrs["cue_fault"] == "swap-speech" and swapped["p_speech"].attrs["stress"] == "swap"
    with pytest.raises(CuebenchError, match="takes no 'stress' argument"):
        cues.annotate(demo_set, detector=_StandinDetector(), narrate=_standin_narrate, cue_fault="speech-off")


def test_table_height_from_attrs_or_objects(demo_set):
    assert cues.table_height(demo_set) == pytest.approx(CUBE[2])
    ds = demo_set.assign_attrs(table_height=-0.5)
    assert cues.table_height(ds) == -0.5
    a = cues.annotate(ds, speech=False)
    assert a.attrs["table_height"] == -0.5
    # A lower table makes the ellipses larger: saliency less peaked, still on the same objects.
    b = cues.annotate(demo_set, speech=False)
    ok = b["gaze_flag"].values == 0
    assert np.all(a["p_gaze"].values.max(-1)[ok] <= b["p_gaze"].values.max(-1)[ok] + 1e-12)


def test_bad_inputs(demo_set):
    with pytest.raises(CuebenchError, match="missing trace 'head_direction'"):
        cues.annotate(demo_set.drop_vars("head_direction"), speech=False)
    with pytest.raises(CuebenchError, match="angular_noise"):
        _noisy(demo_set, "blink")
    with pytest.raises(CuebenchError, match="angular_noise"):
        _noisy(demo_set, -0.1)
    with pytest.raises(CuebenchError, match="cue fault"):
        cues.annotate(demo_set, speech=False, cue_fault="blink")
    with pytest.raises(CuebenchError, match="half_angle"):
        cues.annotate(demo_set, speech=False, half_angle=2.0)
    bad = demo_set.copy()
    bad["head_direction"] = bad["head_direction"] * 0.0
    with pytest.raises(CuebenchError, match="demo 0: direction: zero vector"):
        cues.annotate(bad, speech=False)
    with pytest.raises(CuebenchError, match="expected an xarray Dataset"):
        cues.annotate({"hand": 1})


_HAVE_SPEECH = importlib.util.find_spec("cuebench.models.cues.prosody") is not None and importlib.util.find_spec("cuebench.sim.teacher.voice") is not None
needs_speech = pytest.mark.skipif(not _HAVE_SPEECH, reason="cuebench.models.cues.prosody / cuebench.sim.teacher.voice not present")


@needs_speech
def test_real_speech_pipeline_hears_the_stress_at_the_events(demo_set):
    """cuebench.sim.teacher.voice.narrate + cuebench.models.cues.prosody.default_detector: p^S is high just after THIS and THERE."""
    ds = demo_set.isel(demo=[0, 1])
    out = cues.annotate(ds, seed=0)
    swap = cues.annotate(ds, seed=0, cue_fault="swap-speech")
    none = cues.annotate(ds, seed=0, cue_fault="speech-off")
    tt = out["time"].values
    for k in range(2):
        ps = out["p_speech"].values[k]
        assert np.all(np.isfinite(ps)) and ps.min() >= 0 and ps.max() <= 1
        scale = 8.0 / float(ds["duration"][k])
        hits = []
        for ev in ("grasp_time", "release_time"):
            t_ev = float(ds[ev][k])
            near = (tt >= t_ev - 0.1 * scale) & (tt <= t_ev + 0.6 * scale)
            hits.append(ps[near].max())
            # Swapped stress falls on the words before: less attention right after the event.
            assert swap["p_speech"].values[k, near].mean() < ps[near].mean()
        quiet = np.ones(tt.size, bool)
        for ev in ("grasp_time", "release_time"):
            quiet &= np.abs(tt - float(ds[ev][k])) > 1.5 * scale
        # the default detector is calibrated on the recorded voices' held-out windows: about 0.8 at espeak's stress
        assert min(hits) > 0.75 and np.mean(ps[quiet]) < 0.2
        assert none["p_speech"].values[k].mean() < ps.mean()
    with pytest.raises(CuebenchError, match="stress"):
        cues.annotate(ds, parameters={"speech": {"stress": "mumble"}})


@needs_speech
def test_real_teacher_gives_fig7_like_cues():
    """cuebench.sim.teacher.demonstrator's head traces and narration events: the joint cue (Eq. 3) peaks at the grasp for the
    cylinder and at the release for the cube, as in Fig. 7."""
    teacher = pytest.importorskip("cuebench.sim.teacher.demonstrator")
    ds = teacher.Teacher("expert", seed=1, cue_reliability=1.0).demo_set(3, n_steps=200)  # the scripted cues
    out = cues.annotate(ds, seed=0)
    assert out.attrs["table_height"] == pytest.approx(float(ds.attrs["table_z"]))
    tt = out["time"].values
    pg = out["p_gaze"]
    for k in range(3):
        g, r = float(ds["grasp_time"][k]), float(ds["release_time"][k])
        before = (tt > g - 0.2) & (tt < g)
        carrying = (tt > g + 0.6) & (tt < r - 0.1)
        assert pg.sel(object="cylinder").values[k, before].mean() > 0.6
        assert pg.sel(object="cube").values[k, carrying].mean() > 0.6
    joint = joint_cue_of_set(out)
    g, r = float(ds["grasp_time"].mean()), float(ds["release_time"].mean())
    assert abs(tt[np.argmax(joint.sel(object="cylinder").values)] - g) < 0.7
    assert abs(tt[np.argmax(joint.sel(object="cube").values)] - r) < 0.7


# ---------------------------------------------------------------- the cue registry


def test_registry_lists_gaze_speech_and_pointing_with_the_cue_interface():
    from cuebench.sim.teacher.cue_sources import CUES, check_cue
    from cuebench.sim.teacher.cue_sources import gaze as gaze_cue
    from cuebench.sim.teacher.cue_sources import pointing as pointing_cue
    from cuebench.sim.teacher.cue_sources import speech as speech_cue

    assert CUES == {"gaze": gaze_cue, "speech": speech_cue, "pointing": pointing_cue}
    assert gaze_cue.DIMS == ("demo", "time", "object") and speech_cue.DIMS == ("demo", "time")
    assert len({c.STREAM for c in CUES.values()}) == len(CUES)
    for cue in CUES.values():
        assert check_cue(cue) is cue
    assert cues.gaze_traces is gaze_cue.gaze_traces and cues.speech_traces is speech_cue.speech_traces


def test_check_cue_names_what_is_missing():
    import types

    from cuebench.sim.teacher.cue_sources import check_cue

    fake = types.ModuleType("fake")
    fake.NAME, fake.DIMS = "fake", ("demo", "time")
    with pytest.raises(CuebenchError, match=r"missing \['STREAM'"):
        check_cue(fake)
    fake.STREAM, fake.PARAMETERS, fake.SET_ATTRS, fake.EXTRA_VARS, fake.traces = 9, {}, (), (), lambda ds, seed: None
    fake.DIMS = ("time", "demo")
    with pytest.raises(CuebenchError, match="DIMS must be one of"):
        check_cue(fake)
    fake.DIMS, fake.NAME = ("demo", "time"), "Bad_Name"
    with pytest.raises(CuebenchError, match="cue name"):
        check_cue(fake)


def test_each_cue_draws_from_its_own_stream(demo_set):
    """A cue's trace does not depend on which other cues are computed (noisy gaze, seeded narration)."""
    kw = dict(detector=_StandinDetector(), narrate=_standin_narrate, seed=4)
    noisy = {"gaze": {"angular_noise": 0.02}}
    both = cues.annotate(demo_set, parameters=noisy, **kw)
    gaze_only = cues.annotate(demo_set, cues=("gaze",), parameters=noisy, **kw)
    speech_only = cues.annotate(demo_set, cues=("speech",), **kw)
    np.testing.assert_array_equal(gaze_only["p_gaze"].values, both["p_gaze"].values)
    np.testing.assert_array_equal(speech_only["p_speech"].values, both["p_speech"].values)
    assert "p_speech" not in gaze_only and "p_gaze" not in speech_only and "gaze_flag" not in speech_only
    assert "speech_source" not in gaze_only.attrs and "gaze_angular_noise" not in speech_only.attrs
    # re-annotating with fewer cues drops the traces of the others
    assert "p_speech" not in cues.annotate(both, cues=("gaze",), parameters=noisy, **kw)


def test_annotate_refuses_unknown_cues_and_parameters(demo_set):
    from cuebench.sim.teacher.cue_sources import parse_cues

    with pytest.raises(CuebenchError, match="unknown 'smell'; registered cues are gaze, speech, pointing"):
        cues.annotate(demo_set, cues=("gaze", "smell"))
    with pytest.raises(CuebenchError, match=r"cue gaze: unknown parameters \['colour'\]"):
        cues.annotate(demo_set, cues=("gaze",), parameters={"gaze": {"colour": 1}})
    with pytest.raises(CuebenchError, match="not computed"):
        cues.annotate(demo_set, cues=("gaze",), parameters={"speech": {}})
    assert parse_cues(" gaze, speech ") == ("gaze", "speech")
    for bad, match in (("", "at least one"), ("gaze,gaze", "twice"), ("gaze,smell", "unknown 'smell'")):
        with pytest.raises(CuebenchError, match=match):
            parse_cues(bad)


def test_every_registered_cue_gives_traces_in_its_dims(demo_set):
    from cuebench.sim.teacher.cue_sources import CUES

    params = {"speech": {"detector": _StandinDetector(), "narrate": _standin_narrate}}
    sizes = {**demo_set.sizes, "object": 2}
    # the stand-in teacher has no pointing arm: its head rays stand in for one
    demo_set = demo_set.assign(pointing_position=demo_set["head_position"], pointing_direction=demo_set["head_direction"])
    for name, cue in CUES.items():
        tr = cue.traces(demo_set, 3, **params.get(name, {}))
        assert tr.values.shape == tuple(sizes[d] for d in cue.DIMS)
        assert np.all((tr.values >= 0) & (tr.values <= 1))
        assert set(tr.extra) == set(cue.EXTRA_VARS) and set(cue.SET_ATTRS) <= set(tr.set_attrs)
        assert set(cue.PARAMETERS) >= set(params.get(name, {}))

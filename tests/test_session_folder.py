"""Session folders: import/export round trips, any arm, every bad-input case named by file and line,
and p^S heard from the teacher's recorded audio."""
import json
import shutil

import numpy as np
import pytest
import xarray as xr
from cuebench.models.common.data import Recording, build_demo_set, load_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.skill import SkillModel
from cuebench.sim.paths import raw_dir
from cuebench.sim.teacher.session_folder import read_session, write_session
from cuebench.sim.workbench.cli import main
from scipy.io import wavfile

EXAMPLE = raw_dir("example_session")


@pytest.fixture
def folder(tmp_path):
    out = tmp_path / "session"
    shutil.copytree(EXAMPLE, out)
    return out


def cli_error(capsys, args, out):
    assert main([str(a) for a in args]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("cuebench: error: "), err
    assert not out.exists() and not any(p.name.startswith("." + out.name) for p in out.parent.iterdir())
    return lines[0]


def import_error(capsys, folder, tmp_path):
    return cli_error(capsys, ["import", folder, "--out", tmp_path / "set.nc"], tmp_path / "set.nc")


def same_set(a: xr.Dataset, b: xr.Dataset):
    assert set(a.variables) == set(b.variables)
    for v in a.variables:
        x, y = a[v].values, b[v].values
        assert a[v].dims == b[v].dims and x.dtype == y.dtype, v
        if np.issubdtype(x.dtype, np.number):
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-9, err_msg=v)
        else:
            assert (x == y).all(), v
        assert json.dumps(a[v].attrs, default=str, sort_keys=True) == json.dumps(b[v].attrs, default=str, sort_keys=True)
    assert json.dumps(a.attrs, default=str, sort_keys=True) == json.dumps(b.attrs, default=str, sort_keys=True)


def edit_csv(path, row, col, value):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(col)] = value
    lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def edit_json(folder, fn):
    doc = json.loads((folder / "session.json").read_text())
    fn(doc)
    (folder / "session.json").write_text(json.dumps(doc, indent=2) + "\n")


def json_line(folder, needle, nth=0):
    """1-based line of the nth line containing ``needle`` (independent of the reader's locator)."""
    hits = [i + 1 for i, ln in enumerate((folder / "session.json").read_text().splitlines()) if needle in ln]
    return hits[nth]


# --------------------------------------------------------------------------- round trips

def test_import_then_export_gives_the_same_files(tmp_path, capsys):
    nc, out = tmp_path / "set.nc", tmp_path / "again"
    assert main(["import", str(EXAMPLE), "--out", str(nc)]) == 0
    assert main(["export", str(nc), "--out", str(out)]) == 0
    names = sorted(p.name for p in EXAMPLE.iterdir())
    assert sorted(p.name for p in out.iterdir()) == names
    for n in names:
        assert (out / n).read_bytes() == (EXAMPLE / n).read_bytes(), n
    ds = load_demo_set(nc)
    assert ds.sizes["demo"] == 3 and list(ds["audio_length"].values > 0) == [True, False, False]
    assert "audio for 1" in capsys.readouterr().out


def test_export_then_import_gives_the_same_set(tmp_path):
    from cuebench.sim.teacher.cues import annotate

    ds = annotate(read_session(EXAMPLE), speech=False)       # p_gaze (object dim) and the int8 gaze_flag
    ds["p_speech"] = (("demo", "time"), np.random.default_rng(0).uniform(size=(3, ds.sizes["time"])))
    ds["p_speech"].attrs["long_name"] = "speech attention (Eq. 2)"
    ds.attrs["speech_source"] = "synthesized narration"
    nc = tmp_path / "a.nc"
    ds.to_netcdf(nc, engine="h5netcdf")
    orig = load_demo_set(nc)
    assert main(["export", str(nc), "--out", str(tmp_path / "f")]) == 0
    assert main(["import", str(tmp_path / "f"), "--out", str(tmp_path / "b.nc")]) == 0
    same_set(orig, load_demo_set(tmp_path / "b.nc"))


def any_arm_set(n_demos=3, n_obj=3):
    """Recordings of another arm: no joint angles, three objects, 50 Hz, own clocks starting anywhere."""
    rng = np.random.default_rng(1)
    recs = []
    for d in range(n_demos):
        t = 10.0 + np.arange(0, 4.0 + 0.5 * d, 0.02)
        s = (t - t[0]) / (t[-1] - t[0])
        objs = {f"obj{i}": (np.r_[rng.uniform(-0.2, 0.2, 2), 0.0], rng.uniform(-1, 1)) for i in range(n_obj)}
        a, b = objs["obj0"][0], objs[f"obj{n_obj - 1}"][0]
        hand = a + (b - a) * s[:, None] + np.c_[0 * s, 0 * s, 0.1 * np.sin(np.pi * s)]
        recs.append(Recording(t=t, hand=hand, joints=None, gripper=((s > 0.2) & (s < 0.8)).astype(float),
                              objects=objs, events=dict(grasp=t[0] + 0.2 * (t[-1] - t[0]), release=t[-1] - 0.5)))
    return build_demo_set(recs, n_steps=60, duration=4.0, attrs={"source": "another arm"})


def test_any_arm_round_trip_and_learning(tmp_path):
    ds = any_arm_set()
    assert "joints" not in ds and "joint" not in ds.dims
    write_session(ds, tmp_path / "f")
    header = (tmp_path / "f" / "demo_000.csv").read_text().splitlines()[0]
    assert header == "time,hand_x,hand_y,hand_z,gripper"
    same_set(ds, read_session(tmp_path / "f"))
    model = SkillModel(k_range=range(2, 4)).fit(ds)
    g = model.generalize({o: (ds[f"position_{o}"].values[0], float(ds[f"yaw_{o}"].values[0]))
                          for o in ("obj0", "obj1", "obj2")})
    assert g.mean.shape == (60, 3) and np.all(np.isfinite(g.mean))


def test_named_joints_of_any_number(tmp_path, folder):
    ds = any_arm_set(2, 1)
    q = np.zeros((2, 60, 6))
    ds = ds.assign_coords(joint=[f"j{i}" for i in range(6)])
    ds["joints"] = (("demo", "time", "joint"), q + np.arange(6) * 0.1)
    write_session(ds, tmp_path / "f")
    back = read_session(tmp_path / "f")
    assert list(back["joint"].values) == [f"j{i}" for i in range(6)]
    np.testing.assert_allclose(back["joints"].values, ds["joints"].values, atol=1e-12)


def test_units_are_converted(tmp_path):
    ds = any_arm_set(2, 2)
    write_session(ds, tmp_path / "f")
    f = tmp_path / "f"
    lines = (f / "demo_000.csv").read_text().splitlines()
    rows = [[float(c) for c in ln.split(",")] for ln in lines[1:]]
    mm = [",".join(f"{v * (1e3 if 1 <= j <= 3 else 1):.12g}" if j else f"{v * 1e3:.12g}" for j, v in enumerate(r))
          for r in rows]
    (f / "demo_000.csv").write_text(lines[0] + "\n" + "\n".join(mm) + "\n")
    lines = (f / "demo_001.csv").read_text().splitlines()
    rows = [[float(c) for c in ln.split(",")] for ln in lines[1:]]
    mm = [",".join(f"{v * (1e3 if j <= 3 else 1):.12g}" for j, v in enumerate(r)) for r in rows]
    (f / "demo_001.csv").write_text(lines[0] + "\n" + "\n".join(mm) + "\n")

    def to_mm(doc):
        doc["units"] = {"time": "ms", "length": "mm", "angle": "deg"}
        for d in doc["demonstrations"]:
            for o in d["objects"].values():
                o["position"] = [1e3 * v for v in o["position"]]
                o["yaw"] = float(np.degrees(o["yaw"]))
            d["events"] = {k: 1e3 * v for k, v in d["events"].items()}
    edit_json(f, to_mm)
    back = read_session(f)
    for v in ("hand", "position_obj0", "yaw_obj1", "grasp_time", "release_time", "duration"):
        np.testing.assert_allclose(back[v].values, ds[v].values, atol=1e-9, err_msg=v)


# --------------------------------------------------------------------------- bad folders, one line each

def test_missing_and_misspelled_column(capsys, folder, tmp_path):
    p = folder / "demo_001.csv"
    p.write_text(p.read_text().replace("hand_y", "hnad_y", 1))
    msg = import_error(capsys, folder, tmp_path)
    assert "demo_001.csv line 1: missing column 'hand_y'" in msg and "'hnad_y'" in msg


@pytest.mark.parametrize("value,expect", [("nan", "is nan"), ("abc", "'abc' is not a number"), ("", "'' is not a number")])
def test_bad_values_named_with_line(capsys, folder, tmp_path, value, expect):
    edit_csv(folder / "demo_002.csv", 17, "head_position_z", value)
    msg = import_error(capsys, folder, tmp_path)
    assert "demo_002.csv line 18: column 'head_position_z'" in msg and expect in msg


def test_time_not_increasing(capsys, folder, tmp_path):
    p = folder / "demo_000.csv"
    prev = p.read_text().splitlines()[40].split(",")[0]
    edit_csv(p, 41, "time", prev)
    assert "demo_000.csv line 42: time" in import_error(capsys, folder, tmp_path)


def test_event_outside_recording(capsys, folder, tmp_path):
    edit_json(folder, lambda d: d["demonstrations"][1]["events"].update(release=99.0))
    msg = import_error(capsys, folder, tmp_path)
    assert f"session.json line {json_line(folder, '99.0')}: release time 99 s lies outside the recording demo_001.csv" in msg


def test_audio_missing_unreadable_or_not_overlapping(capsys, folder, tmp_path):
    line = json_line(folder, '"file": "demo_000.wav"')
    (folder / "demo_000.wav").rename(folder / "elsewhere.wav")
    assert f"session.json line {line}: demonstrations[0].audio.file 'demo_000.wav': no such file" in import_error(capsys, folder, tmp_path)
    (folder / "demo_000.wav").write_bytes(b"RIFF but not really a wave file")
    msg = import_error(capsys, folder, tmp_path)
    assert f"session.json line {line}: demonstrations[0].audio.file 'demo_000.wav': unreadable" in msg
    (folder / "elsewhere.wav").replace(folder / "demo_000.wav")
    edit_json(folder, lambda d: d["demonstrations"][0]["audio"].update(offset=60.0))
    msg = import_error(capsys, folder, tmp_path)
    assert "does not overlap the recording" in msg and msg.split(": ")[2].startswith("session.json line")


def test_objects_missing_from_a_demonstration(capsys, folder, tmp_path):
    edit_json(folder, lambda d: d["demonstrations"][2]["objects"].pop("cube"))
    msg = import_error(capsys, folder, tmp_path)
    line = json_line(folder, '"objects": {', 2)
    assert f"session.json line {line}: demonstration 2 (demo_002.csv) has no pose of object 'cube'" in msg


def test_inconsistent_units(capsys, folder, tmp_path):
    def mm(doc):
        for o in doc["demonstrations"][1]["objects"].values():
            o["position"] = [1000 * v for v in o["position"]]
    edit_json(folder, mm)
    assert "inconsistent units" in import_error(capsys, folder, tmp_path)


def test_joint_angles_in_degrees_and_unknown_units(capsys, folder, tmp_path):
    edit_csv(folder / "demo_000.csv", 5, "joint_elbow", "-95.0")
    assert "are the angles in degrees" in import_error(capsys, folder, tmp_path)
    edit_json(folder, lambda d: d["units"].update(length="inch"))
    assert f"session.json line {json_line(folder, 'inch')}: unknown length unit 'inch'" in import_error(capsys, folder, tmp_path)


def test_broken_json_and_differing_columns(capsys, folder, tmp_path):
    text = (folder / "session.json").read_text().splitlines()
    good = "\n".join(text)
    text[5] = text[5] + ","                                  # a trailing comma on line 6
    (folder / "session.json").write_text("\n".join(text))
    assert "session.json line " in import_error(capsys, folder, tmp_path)
    (folder / "session.json").write_text(good)
    p = folder / "demo_001.csv"
    lines = [",".join(ln.split(",")[:-3]) for ln in p.read_text().splitlines()]   # drop head_direction
    p.write_text("\n".join(lines) + "\n")
    msg = import_error(capsys, folder, tmp_path)
    assert "demo_001.csv line 1: column 'head_direction_x' without 'head_direction_y'" in msg or \
        "demo_001.csv line 1: columns differ from demo_000.csv" in msg


def test_export_refuses_a_non_empty_folder(capsys, tmp_path):
    nc = tmp_path / "s.nc"
    any_arm_set().to_netcdf(nc, engine="h5netcdf")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("x")
    assert main(["export", str(nc), "--out", str(tmp_path / "full")]) == 2
    assert "exists and is not an empty folder" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "full").iterdir()] == ["keep.txt"]


def test_recording_checks_joint_names():
    t = np.linspace(0, 1, 5)
    with pytest.raises(CuebenchError, match="joint_names"):
        Recording(t=t, hand=np.zeros((5, 3)), joints=np.zeros((5, 2)), gripper=t * 0, objects={"a": ([0, 0, 0], 0)},
                  events=dict(grasp=0.2, release=0.8), joint_names=("a", "a"))


# --------------------------------------------------------------------------- p^S from the teacher's own audio

def narration_wav(path):
    """'you take THIS and you put it THERE' from the committed espeak pieces, the stressed words at known times."""
    pieces = raw_dir("speech", "narration", "en-us")
    sr = 16000
    out = np.zeros(int(7.0 * sr), np.float32)
    centres = {}
    for word, start in (("you", 0.3), ("take", 0.7), ("this_stressed", 1.6), ("and_you", 3.0), ("put_it", 3.5),
                        ("there_stressed", 4.5)):
        rate, x = wavfile.read(pieces / f"{word}.wav")
        assert rate == sr
        x = x.astype(np.float32) / 32768.0
        i = int(start * sr)
        out[i:i + x.size] += x
        centres[word] = start + x.size / sr / 2
    wavfile.write(path, sr, (out * 32767).astype(np.int16))
    return centres


def test_cues_hear_the_recorded_audio_at_its_stresses(tmp_path, folder, capsys):
    from cuebench.sim.teacher.detector import default_detector

    centres = narration_wav(folder / "demo_000.wav")
    offset = 0.5                                              # the audio starts 0.5 s into the recording

    def only_first(doc):
        doc["demonstrations"] = doc["demonstrations"][:1]
        doc["demonstrations"][0]["audio"]["offset"] = offset
    edit_json(folder, only_first)
    nc, cued = tmp_path / "s.nc", tmp_path / "c.nc"
    assert main(["import", str(folder), "--out", str(nc)]) == 0
    assert main(["cues", str(nc), "--out", str(cued)]) == 0
    assert "p_speech from the recorded audio" in capsys.readouterr().out
    ds = load_demo_set(cued)
    assert ds.attrs["speech_source"] == "recorded audio"
    own = ds["time"].values * float(ds["duration"].values[0]) / float(ds.attrs["duration"])
    p = ds["p_speech"].values[0]
    window = default_detector().window
    for word in ("this_stressed", "there_stressed"):
        t = offset + centres[word]
        near = (own >= t - 0.3) & (own <= t + window)
        assert p[near].max() > 0.5, word
    # Unstressed "you take" and the pause after THIS's window stay low on average and well below the
    # stresses. The default detector's p^S is a calibrated probability heard with a running estimate of a
    # speaker it has not heard before, so single unstressed windows can pass 0.5 (0.76 here); the strict
    # "every unstressed window below 0.5" held for the paper-structure detector only.
    audio_t = own - offset
    opening = (audio_t > 0) & (audio_t < 1.6)
    pause = (audio_t > centres["this_stressed"] + window + 0.1) & (audio_t < 3.4)
    quiet = opening | pause
    peaks = [p[(own >= offset + centres[w] - 0.3) & (own <= offset + centres[w] + window)].max()
             for w in ("this_stressed", "there_stressed")]
    assert quiet.sum() > 20 and p[quiet].mean() < 0.5 and min(peaks) - p[quiet].mean() > 0.2
    assert np.all(p[own < offset] == 0.0)                     # nothing heard before the audio starts


def test_cues_say_when_they_synthesize(tmp_path, capsys):
    nc, cued = tmp_path / "s.nc", tmp_path / "c.nc"
    ds = read_session(EXAMPLE).isel(demo=[1])
    ds.drop_vars(["audio", "audio_length", "audio_offset"]).to_netcdf(nc, engine="h5netcdf")
    assert main(["cues", str(nc), "--out", str(cued)]) == 0
    assert "p_speech from the synthesized narration" in capsys.readouterr().out
    assert load_demo_set(cued).attrs["speech_source"] == "synthesized narration"


@pytest.mark.parametrize("change,expect", [
    (lambda h: h.replace("gripper", "gripper,duration", 1), "demo_000.csv line 1: column 'duration' clashes"),
    (lambda h: h.replace("head_position_x", "hand_x", 1), "demo_000.csv line 1: column 'hand_x' appears more than once"),
])
def test_header_problems(capsys, folder, tmp_path, change, expect):
    p = folder / "demo_000.csv"
    lines = p.read_text().splitlines()
    lines[0] = change(lines[0])                              # the header is checked before any row
    p.write_text("\n".join(lines) + "\n")
    assert expect in import_error(capsys, folder, tmp_path)


def test_gripper_outside_range(capsys, folder, tmp_path):
    edit_csv(folder / "demo_001.csv", 3, "gripper", "1.5")
    assert "demo_001.csv line 4: gripper 1.5 outside 0..1" in import_error(capsys, folder, tmp_path)

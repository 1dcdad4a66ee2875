"""Files with only ``p_gaze`` and ``p_speech`` read as they always did under the cue registry.

``tests/data`` holds files written by the code that knew only those two cues: ``legacy_cues_set.nc``
(a naive teacher's session, seed 7, 3 demonstrations, every 4th of the 200 time steps, annotated),
the session folder ``legacy_cues_session`` written from it (``p_gaze_<object>`` and ``p_speech``
columns), and ``legacy_cues_expected.npz``: what that code computed from them (Eq. 3's joint
spotlight of the set and of the folder, the per-demonstration cue of the cue models, the folder's
traces). The registry must find the two cues in these files and give the same bits.
"""
from pathlib import Path

import numpy as np
import pytest
from cuebench.models.bayesian.bayes_compare import session_arrays
from cuebench.models.common.data import load_demo_set
from cuebench.models.cues.fusion import cue_names, joint_cue_of_set
from cuebench.sim.paths import raw_dir
from cuebench.sim.teacher.session_folder import read_session, write_session

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="module")
def expected():
    with np.load(DATA / "legacy_cues_expected.npz") as z:
        return dict(z)


def test_a_set_written_before_reads_the_same(expected):
    ds = load_demo_set(DATA / "legacy_cues_set.nc")
    assert cue_names(ds) == ("gaze", "speech")
    np.testing.assert_array_equal(joint_cue_of_set(ds).values, expected["joint"])
    np.testing.assert_array_equal(session_arrays(ds)["cue"], expected["cue"])
    a = session_arrays(ds)["traces"]
    np.testing.assert_array_equal(a["gaze"].mean(0) * a["speech"].mean(0)[:, None], expected["joint"])


def test_a_session_folder_written_before_reads_the_same(expected, tmp_path):
    ds = read_session(DATA / "legacy_cues_session")
    assert cue_names(ds) == ("gaze", "speech") and ds["p_gaze"].dims == ("demo", "time", "object")
    np.testing.assert_array_equal(ds["p_gaze"].values, expected["folder_p_gaze"])
    np.testing.assert_array_equal(ds["p_speech"].values, expected["folder_p_speech"])
    np.testing.assert_array_equal(joint_cue_of_set(ds).values, expected["folder_joint"])
    # written again, the folder has the same columns
    again = write_session(ds, tmp_path / "again")
    first = (DATA / "legacy_cues_session" / "demo_000.csv").read_text().splitlines()[0]
    assert (again / "demo_000.csv").read_text().splitlines()[0] == first


def test_the_example_session_without_cue_columns_has_no_cues():
    ds = read_session(raw_dir("example_session"))
    assert cue_names(ds) == ()


def test_a_new_per_object_cue_goes_through_a_session_folder(tmp_path):
    ds = load_demo_set(DATA / "legacy_cues_set.nc")
    flat = ds.assign(p_flat=(("demo", "time", "object"), np.full(ds["p_gaze"].shape, 1.0)))
    back = read_session(write_session(flat, tmp_path / "flat"))
    assert cue_names(back) == ("flat", "gaze", "speech") and back["p_flat"].dims == ("demo", "time", "object")
    np.testing.assert_array_equal(joint_cue_of_set(back).values, joint_cue_of_set(read_session(DATA / "legacy_cues_session")).values)

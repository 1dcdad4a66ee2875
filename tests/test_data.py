"""Demonstration sets: rescaling (Table I), validation, NetCDF round trip."""
import numpy as np
import pytest
import xarray as xr
from cuebench.models.common.data import (
    Recording,
    build_demo_set,
    concat_demo_sets,
    load_demo_set,
    object_names,
    resample,
    save_demo_set,
    select_demos,
    validate_demo_set,
)
from cuebench.models.common.errors import CuebenchError


def recording(duration=6.0, n=None, seed=0, t0=1.0):
    rng = np.random.default_rng(seed)
    n = n or int(duration * 100) + 1
    t = t0 + np.linspace(0, duration, n)
    s = (t - t0) / duration
    hand = np.column_stack([s, s ** 2, np.sin(s)]) + 0.001 * rng.standard_normal((n, 3))
    return Recording(t=t, hand=hand, joints=np.column_stack([s] * 4), gripper=(s > 0.3) & (s < 0.7),
                     objects={"cylinder": ([0.1, -0.1, 0.02], 0.0), "cube": ([0.12, 0.05, 0.02], 0.3)},
                     events={"grasp": t0 + 0.3 * duration, "release": t0 + 0.7 * duration},
                     traces={"head_position": np.tile([0.0, 0.0, 0.4], (n, 1))})


def test_rescaling_maps_events_and_shapes():
    recs = [recording(6.0, seed=0), recording(9.0, seed=1)]
    ds = build_demo_set(recs, n_steps=100, duration=8.0)
    assert ds.sizes == {"demo": 2, "time": 100, "space": 3, "joint": 4}
    np.testing.assert_allclose(ds["grasp_time"], 0.3 * 8.0)
    np.testing.assert_allclose(ds["release_time"], 0.7 * 8.0)
    np.testing.assert_allclose(ds["duration"], [6.0, 9.0])
    # the rescaled hand path is the same function of phase for both recordings
    s = ds["time"].values / 8.0
    np.testing.assert_allclose(ds["hand"].sel(space="y").values, np.tile(s ** 2, (2, 1)), atol=0.01)
    assert object_names(ds) == ["cylinder", "cube"]
    assert ds["head_position"].dims == ("demo", "time", "space")


def test_resample_is_linear_interpolation():
    t = np.array([0.0, 1.0, 3.0])
    v = np.array([[0.0, 1.0], [2.0, 3.0], [6.0, 7.0]])
    tt = np.array([0.0, 0.5, 2.0, 3.0])
    for j in range(2):
        np.testing.assert_allclose(resample(t, v, tt)[:, j], np.interp(tt, t, v[:, j]))


def test_netcdf_round_trip(tmp_path):
    ds = build_demo_set([recording(seed=i) for i in range(3)], n_steps=50)
    p = save_demo_set(ds, tmp_path / "demos.nc")
    back = load_demo_set(p)
    xr.testing.assert_identical(back, ds)
    assert not any(f.name.startswith(".") for f in tmp_path.iterdir()), "temporary file left behind"
    sub = select_demos(back, [2, 0])
    assert list(sub["demo"].values) == [0, 1]
    both = concat_demo_sets([ds, sub])
    assert both.sizes["demo"] == 5


@pytest.mark.parametrize("kwargs,msg", [
    (dict(t=np.array([0.0, 1.0, 1.0])), "strictly increasing"),
    (dict(hand=np.zeros((3, 2))), "shape"),
    (dict(hand=np.array([[0, 0, np.nan]] * 3)), "NaN"),
    (dict(events={"grasp": 0.5}), "release"),
    (dict(events={"grasp": 5.0, "release": 0.5}), "outside"),
    (dict(objects={}), "at least one object"),
    (dict(t=np.array([0.0])), "too few"),
])
def test_recording_checks(kwargs, msg):
    base = dict(t=np.array([0.0, 1.0, 2.0]), hand=np.zeros((3, 3)), joints=np.zeros((3, 4)),
                gripper=np.zeros(3), objects={"cube": ([0, 0, 0], 0.0)}, events={"grasp": 0.5, "release": 1.5})
    base.update(kwargs)
    with pytest.raises(CuebenchError, match=msg):
        Recording(**base)


def test_validation_errors(tmp_path):
    ds = build_demo_set([recording()], n_steps=20)
    with pytest.raises(CuebenchError, match="missing dimension 'demo'"):
        validate_demo_set(ds.isel(demo=0))
    bad = ds.copy(deep=True)
    bad["hand"][0, 3, 1] = np.nan
    with pytest.raises(CuebenchError, match="'hand' contains NaN"):
        validate_demo_set(bad)
    with pytest.raises(CuebenchError, match="strictly increasing"):
        validate_demo_set(ds.assign_coords(time=ds["time"].values[::-1]))
    with pytest.raises(CuebenchError, match="need at least 2"):
        validate_demo_set(ds, min_demos=2)
    with pytest.raises(CuebenchError, match="missing variable 'hand'"):
        validate_demo_set(ds.drop_vars("hand"))
    (tmp_path / "junk.nc").write_bytes(b"\x00junk")
    with pytest.raises(CuebenchError, match="not a readable NetCDF"):
        load_demo_set(tmp_path / "junk.nc")
    with pytest.raises(CuebenchError, match="no such file"):
        load_demo_set(tmp_path / "none.nc")
    with pytest.raises(CuebenchError, match="objects"):
        r2 = recording()
        r2.objects = {"cube": r2.objects["cube"]}
        build_demo_set([recording(), r2])

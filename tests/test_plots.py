"""cuebench.sim.workbench.plots: the geometry it draws (ellipses, cone rays, ray-plane hits) and the plot helpers' data."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from cuebench.models.cues import gaze  # noqa: E402
from cuebench.models.common.errors import CuebenchError  # noqa: E402
from cuebench.sim.workbench import plots  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st


def _maha(x, mean, cov):
    d = x - mean
    return np.sqrt(np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d))


@settings(max_examples=30, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.01, 2), st.floats(0.01, 2), st.floats(-0.9, 0.9),
       st.floats(0.5, 3))
def test_ellipse_points_lie_at_the_mahalanobis_radius(mx, my, sx, sy, rho, k):
    cov = np.array([[sx * sx, rho * sx * sy], [rho * sx * sy, sy * sy]])
    pts = plots.ellipse_points([mx, my], cov, n_std=k, n=50)
    assert pts.shape == (50, 2)
    np.testing.assert_allclose(_maha(pts, np.array([mx, my]), cov), k, rtol=1e-9)
    np.testing.assert_allclose(pts[0], pts[-1], atol=1e-12)  # closed curve


@settings(max_examples=30, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(np.radians(-85), np.radians(-30)), st.floats(np.radians(2), np.radians(20)))
def test_cone_rays_hit_the_table_on_the_gaze_ellipse(azimuth, elevation, theta):
    d = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    rays = plots.cone_rays(d, theta, n=16)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(rays @ d, np.cos(theta), rtol=1e-12)
    apex = np.array([0.1, -0.2, 0.4])
    origin, axes = gaze.table_plane(-0.03)
    hits = plots.ray_plane_hits(apex, rays, origin, axes)
    mean, cov = gaze.gaze_ellipse(apex, d, theta, origin, axes)
    np.testing.assert_allclose(_maha(hits, mean, cov), 1.0, atol=1e-8)


def test_ray_plane_hits_parallel_and_behind_are_nan():
    origin, axes = gaze.table_plane(0.0)
    hits = plots.ray_plane_hits([0, 0, 1.0], [[1, 0, 0], [0, 0, 1], [0, 0, -1]], origin, axes)
    assert np.isnan(hits[0]).all() and np.isnan(hits[1]).all()
    np.testing.assert_allclose(hits[2], [0.0, 0.0])


def test_plot_helpers_draw_the_data():
    fig, ax = plt.subplots()
    t = np.linspace(0, 2, 21)
    p = np.column_stack([np.linspace(0, 1, 21), 1 - np.linspace(0, 1, 21)])
    lines = plots.plot_saliency(ax, t, p, ["cylinder", "cube"])
    np.testing.assert_array_equal(lines[1].get_ydata(), p[:, 1])
    assert lines[0].get_color() == "tab:red" and lines[1].get_linestyle() == "--"
    w = plots.mark_window(ax, 0.3, 0.5)  # cut at 0 (Table III: W = t_j when t_j < W)
    assert [ln.get_xdata()[0] for ln in w] == [0.0, 0.3]
    ev = plots.mark_events(ax, {"grasp": 1.0, "release": 1.5}, names=("grasp", "release", "this"))
    assert [ln.get_xdata()[0] for ln in ev] == [1.0, 1.5]
    fig2, ax2 = plt.subplots()
    art = plots.plot_rates(ax2, ["a", "b"], [0.5, 0.8], [[0.3, 0.7], [0.6, 0.9]], reference=0.5)
    np.testing.assert_allclose(art.lines[0].get_xdata(), [0.5, 0.8])
    plt.close("all")


@pytest.mark.parametrize("call, msg", [
    (lambda: plots.ellipse_points([0, 0], [[1, 2], [2, 1]]), "positive definite"),
    (lambda: plots.ellipse_points([0, 0], np.eye(2), n=2), "at least 3"),
    (lambda: plots.ellipse_points([0, 0], np.eye(2), n_std=0), "n_std"),
    (lambda: plots.ellipse_points([0, np.nan], np.eye(2)), "NaN"),
    (lambda: plots.cone_rays([0, 0, 0], 0.1), "zero vector"),
    (lambda: plots.cone_rays([0, 0, -1], 2.0), "half_angle"),
    (lambda: plots.mark_window(None, 1.0, 0.0), "positive"),
])
def test_bad_inputs(call, msg):
    with pytest.raises(CuebenchError, match=msg):
        call()


def test_bad_plot_inputs():
    fig, ax = plt.subplots()
    with pytest.raises(CuebenchError, match="every interval"):
        plots.plot_rates(ax, ["a"], [0.5], [[0.6, 0.7]])
    with pytest.raises(CuebenchError, match="labels"):
        plots.plot_rates(ax, ["a", "b"], [0.5], [[0.4, 0.7]])
    with pytest.raises(CuebenchError, match=r"\[0, 1\]"):
        plots.plot_saliency(ax, [0, 1], [[0.5, 1.5], [0.5, 0.5]], ["cylinder", "cube"])
    with pytest.raises(CuebenchError, match="names"):
        plots.plot_saliency(ax, [0, 1], [[0.5, 0.5], [0.5, 0.5]], ["cylinder"])
    plt.close("all")

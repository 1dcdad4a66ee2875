"""Gaze ellipse and saliency (Table II, Eq. 1): geometry against ray casting, invariants, degenerate cuts."""
import warnings

import numpy as np
import pytest
from cuebench.models.cues import gaze
from cuebench.models.common.errors import CuebenchError
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from scipy.stats import multivariate_normal

XY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
O = np.zeros(3)


def _scene(h, phi, psi, theta):
    """Apex at height h over z=0 looking down at elevation phi, azimuth psi."""
    apex = np.array([0.0, 0.0, h])
    d = np.array([np.cos(phi) * np.cos(psi), np.cos(phi) * np.sin(psi), -np.sin(phi)])
    return apex, d


def _rigid(rotvec, shift):
    Q = Rotation.from_rotvec(rotvec).as_matrix()
    return Q, np.asarray(shift, float)


def _basis_perp(d):
    a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


ellipse_cases = st.tuples(
    st.floats(0.2, 2.0),                       # apex height (m)
    st.floats(0.02, 0.6),                      # half angle (rad)
    st.floats(0.05, 1.0),                      # extra elevation over the half angle (rad)
    st.floats(-np.pi, np.pi),                  # azimuth
    st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),   # scene rotation vector
    st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),   # scene translation
)


def _general_scene(case):
    h, theta, extra, psi, rv, sh = case
    phi = min(theta + extra, np.pi / 2)
    apex, d = _scene(h, phi, psi, theta)
    Q, s = _rigid(rv, sh)
    return theta, Q @ apex + s, Q @ d, Q @ O + s, XY @ Q.T


@settings(max_examples=60, deadline=None)
@given(ellipse_cases)
def test_boundary_equals_ray_plane_intersections(case):
    theta, apex, d, t2, axes = _general_scene(case)
    mean, cov = gaze.gaze_ellipse(apex, d, theta, t2, axes)
    normal = np.cross(axes[0], axes[1])
    # Rays on the cone's surface, intersected with the plane (independent of Table II).
    e1, e2 = _basis_perp(d)
    phis = np.linspace(0, 2 * np.pi, 37)
    u = np.cos(theta) * d + np.sin(theta) * (np.cos(phis)[:, None] * e1 + np.sin(phis)[:, None] * e2)
    s = ((t2 - apex) @ normal) / (u @ normal)
    assert np.all(s > 0)
    hits = apex + s[:, None] * u
    y = (hits - t2) @ axes.T
    maha = np.einsum("ni,ij,nj->n", y - mean, np.linalg.inv(cov), y - mean)
    np.testing.assert_allclose(maha, 1.0, rtol=1e-7)
    # Converse: the Gaussian's unit ellipse, lifted to 3-D, lies on the forward cone.
    L = np.linalg.cholesky(cov)
    pts = mean + np.stack([np.cos(phis), np.sin(phis)], 1) @ L.T
    X = t2 + pts @ axes - apex
    cosang = (X @ d) / np.linalg.norm(X, axis=1)
    np.testing.assert_allclose(cosang, np.cos(theta), rtol=0, atol=1e-9)


def test_perpendicular_cone_is_circle():
    h, theta = 0.8, np.deg2rad(7.0)
    mean, cov = gaze.gaze_ellipse([0.3, -0.2, h + 0.1], [0, 0, -2.0], theta, [0, 0, 0.1], XY)
    np.testing.assert_allclose(mean, [0.3, -0.2], atol=1e-12)
    np.testing.assert_allclose(cov, (h * np.tan(theta)) ** 2 * np.eye(2), rtol=1e-12, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(ellipse_cases, st.floats(-np.pi, np.pi), st.lists(st.floats(-1, 1), min_size=2, max_size=2))
def test_invariance_under_scene_motion_and_plane_frame(case, gamma, shift2):
    h, theta, extra, psi, rv, sh = case
    apex, d = _scene(h, min(theta + extra, np.pi / 2), psi, theta)
    rng = np.random.default_rng(0)
    objs = np.c_[rng.uniform(-1, 1, (3, 2)), rng.uniform(0, 0.05, 3)]
    m0, c0 = gaze.gaze_ellipse(apex, d, theta, O, XY)
    p0 = gaze.saliency(apex[None], d[None], theta, O, XY, objs)
    # Move and rotate the whole scene: plane coordinates and saliency unchanged.
    Q, s = _rigid(rv, sh)
    m1, c1 = gaze.gaze_ellipse(Q @ apex + s, Q @ d, theta, s, XY @ Q.T)
    p1 = gaze.saliency((Q @ apex + s)[None], (Q @ d)[None], theta, s, XY @ Q.T, objs @ Q.T + s)
    np.testing.assert_allclose(m1, m0, atol=1e-9 * (1 + np.abs(m0).max()))
    np.testing.assert_allclose(c1, c0, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(p1, p0, atol=1e-7)
    # Re-parametrise the plane (rotate its axes in-plane, move its origin): y' = G (y - s2).
    G = np.array([[np.cos(gamma), -np.sin(gamma)], [np.sin(gamma), np.cos(gamma)]])
    s2 = np.asarray(shift2)
    m2, c2 = gaze.gaze_ellipse(apex, d, theta, O + s2 @ XY, G @ XY)
    np.testing.assert_allclose(m2, G @ (m0 - s2), atol=1e-9 * (1 + np.abs(m0).max()))
    np.testing.assert_allclose(c2, G @ c0 @ G.T, rtol=1e-7, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_saliency_sums_to_one_and_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    n, m = 20, int(rng.integers(1, 5))
    theta = rng.uniform(0.05, 0.4)
    apex = np.c_[rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(0.4, 1.0, n)]
    target = np.c_[rng.uniform(-0.5, 0.5, (n, 2)), np.zeros(n)]
    d = target - apex
    objs = np.c_[rng.uniform(-0.5, 0.5, (m, 2)), np.zeros(m)]
    p, flags = gaze.saliency(apex, d, theta, O, XY, objs, return_flags=True)
    assert p.shape == (n, m) and np.all(flags == gaze.ELLIPSE)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    mean, cov, _ = gaze.gaze_ellipses(apex, d, theta, O, XY)
    L = np.array([[multivariate_normal(mean[j], cov[j]).pdf(objs[i, :2]) for i in range(m)] for j in range(n)])
    ok = L.sum(axis=1) > 1e-250
    np.testing.assert_allclose(p[ok], L[ok] / L[ok].sum(axis=1, keepdims=True), rtol=1e-6, atol=1e-12)


def test_far_objects_do_not_underflow_to_nan():
    # Narrow cone, objects kilometres away: every likelihood underflows in linear space.
    apex = np.array([[0.0, 0.0, 1.0]])
    d = np.array([[0.0, 0.0, -1.0]])
    objs = np.array([[1000.0, 0.0, 0.0], [1500.0, 0.0, 0.0], [-3000.0, 10.0, 0.0]])
    p = gaze.saliency(apex, d, 0.01, O, XY, objs)
    assert np.all(np.isfinite(p))
    np.testing.assert_allclose(p.sum(), 1.0)
    assert np.argmax(p[0]) == 0 and p[0, 0] > 0.999


def test_object_height_is_projected_onto_the_plane():
    apex, d = np.array([[0.0, 0.0, 1.0]]), np.array([[0.2, 0.1, -1.0]])
    objs = np.array([[0.1, 0.0, 0.0], [0.3, 0.2, 0.0]])
    p0 = gaze.saliency(apex, d, 0.2, O, XY, objs)
    p1 = gaze.saliency(apex, d, 0.2, O, XY, objs + [0, 0, 0.04])
    np.testing.assert_allclose(p1, p0)


def test_batched_equals_per_step():
    rng = np.random.default_rng(3)
    apex = np.c_[rng.uniform(-0.2, 0.2, (15, 2)), rng.uniform(0.5, 1.0, 15)]
    d = np.c_[rng.uniform(-0.5, 0.5, (15, 2)), -np.ones(15)]
    mean, cov, flags = gaze.gaze_ellipses(apex, d, 0.15, O, XY)
    assert np.all(flags == gaze.ELLIPSE)
    for j in range(15):
        m1, c1 = gaze.gaze_ellipse(apex[j], d[j], 0.15, O, XY)
        np.testing.assert_allclose(mean[j], m1, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(cov[j], c1, rtol=1e-13, atol=1e-15)


def _degenerate_rows(theta):
    h = 0.7
    rows = {
        gaze.ELLIPSE: _scene(h, np.pi / 3, 0.3, theta),
        gaze.PARABOLA: _scene(h, theta, 0.8, theta),
        gaze.HYPERBOLA: _scene(h, theta / 3, -1.0, theta),
        gaze.BEHIND: (np.array([0, 0, h]), np.array([0.1, 0.2, 1.0])),     # looking up, away from the table
        gaze.APEX_ON_PLANE: (np.array([0.2, 0.1, 0.0]), np.array([0.0, 0.3, -1.0])),
    }
    flags = np.array(list(rows))
    apex = np.array([r[0] for r in rows.values()])
    d = np.array([r[1] for r in rows.values()])
    return flags, apex, d


def test_degenerate_cuts_are_flagged_and_uniform_never_nan():
    theta = 0.2
    want, apex, d = _degenerate_rows(theta)
    objs = np.array([[0.3, 0.0, 0.0], [0.0, 0.4, 0.0], [5.0, 5.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")                 # not even a RuntimeWarning
        p, flags = gaze.saliency(apex, d, theta, O, XY, objs, return_flags=True)
        pz = gaze.saliency(apex, d, theta, O, XY, objs, on_degenerate="zero")
        mean, cov, f2 = gaze.gaze_ellipses(apex, d, theta, O, XY)
    np.testing.assert_array_equal(flags, want)
    np.testing.assert_array_equal(f2, want)
    bad = want != gaze.ELLIPSE
    np.testing.assert_allclose(p[bad], 1 / 3)
    np.testing.assert_allclose(pz[bad], 0.0)
    np.testing.assert_allclose(pz[~bad], p[~bad])
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
    np.testing.assert_allclose(cov[bad], 0.0)
    np.testing.assert_allclose(mean[bad], apex[bad][:, :2])       # foot of the apex
    for j in np.flatnonzero(bad):
        with pytest.raises(CuebenchError, match=gaze.FLAG_NAMES[want[j]]):
            gaze.gaze_ellipse(apex[j], d[j], theta, O, XY)


def test_uniform_rule_is_the_limit_of_a_widening_ellipse():
    theta = 0.2
    objs = np.array([[0.3, 0.0, 0.0], [0.0, 0.4, 0.0], [-0.2, -0.1, 0.0]])
    gaps = [0.3, 1e-2, 1e-4]
    dev = []
    for g in gaps:
        a, d = _scene(0.7, theta + g, 0.5, theta)
        p = gaze.saliency(a[None], d[None], theta, O, XY, objs)
        dev.append(np.abs(p - 1 / 3).max())
    assert dev[0] > dev[1] > dev[2] and dev[2] < 1e-3


def test_gaze_towards_an_object_selects_it():
    objs = np.array([[0.35, -0.1, 0.0], [0.35, 0.12, 0.0]])
    apex = np.array([[0.9, 0.0, 0.45], [0.9, 0.0, 0.45]])
    d = objs - apex
    p = gaze.saliency(apex, d, np.deg2rad(5), O, XY, objs)
    assert p[0, 0] > 0.9 and p[1, 1] > 0.9


@pytest.mark.parametrize("kwargs, match", [
    (dict(apex=[[np.nan, 0, 1]]), "apex: contains NaN"),
    (dict(apex=[[0, 0, 1, 2]]), "shape"),
    (dict(direction=[[0, 0, 0]]), "direction: zero vector at time step 0"),
    (dict(direction=[[0, 0, -1], [0, 0, -1]]), "different numbers of time steps"),
    (dict(half_angle=0.0), "half_angle"),
    (dict(half_angle=np.pi / 2), "half_angle"),
    (dict(half_angle=-0.1), "half_angle"),
    (dict(half_angle=np.inf), "half_angle"),
    (dict(plane_axes=[[1, 0, 0], [1, 1, 0]]), "orthonormal"),
    (dict(plane_axes=[[2, 0, 0], [0, 1, 0]]), "orthonormal"),
    (dict(plane_axes=[[1, 0, 0]]), "plane_axes: expected shape"),
    (dict(plane_origin=[0, 0]), "plane_origin"),
    (dict(object_positions=[[0, 0]]), "object_positions"),
    (dict(object_positions=np.zeros((0, 3))), "object_positions"),
    (dict(object_positions=[[0, np.nan, 0]]), "object_positions: contains NaN"),
    (dict(on_degenerate="nan"), "on_degenerate"),
])
def test_bad_inputs_raise(kwargs, match):
    args = dict(apex=[[0, 0, 1]], direction=[[0, 0, -1]], half_angle=0.1, plane_origin=O, plane_axes=XY,
                object_positions=[[0, 0, 0], [0.2, 0, 0]])
    args.update(kwargs)
    with pytest.raises(CuebenchError, match=match):
        gaze.saliency(**args)


def test_scalar_form_checks_shape():
    with pytest.raises(CuebenchError, match="apex"):
        gaze.gaze_ellipse([[0, 0, 1], [0, 0, 1]], [0, 0, -1], 0.1, O, XY)

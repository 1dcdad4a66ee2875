"""Situations of the stacking task: the objects, the reachable table, and sampling new situations.

Pure geometry (no physics): object sizes, the table height, the reachable
annulus of the table (checked with the closed-form IK), the rules a situation
must satisfy, and seeded sampling of situations. The PyBullet world that
plays a situation out is :mod:`cuebench.sim.world.stacking`.

Frame: robot base (waist), x forward, y left, z up (m). Object positions are
their centres resting on the table.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from cuebench.models.common.checks import as_float_array
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import ik
from cuebench.sim.robot.kinematics import JOINT_LIMITS, shoulder_position

__all__ = [
    "TABLE_Z", "CYL_RADIUS", "CYL_HEIGHT", "CUBE_SIZE", "GRASP_TOL", "RELEASE_CLEARANCE",
    "REGION_RADIUS", "REGION_AZIMUTH", "MIN_DISTANCE", "NO_OVERLAP", "MAX_DISTANCE", "JOINT_MARGIN",
    "cylinder_z", "cube_z", "grasp_height", "release_height", "Situation", "key_points",
    "reachable_elevations", "check_situation", "sample_situations", "YAW_LEVER", "situation_features",
    "nearest_distance",
]

TABLE_Z = -0.03           # table top height in the base frame (m)
CYL_RADIUS = 0.015
CYL_HEIGHT = 0.06
CUBE_SIZE = 0.04
GRASP_TOL = 0.02          # hand point to cylinder centre (m) for the grasp to take
RELEASE_CLEARANCE = 0.006  # nominal cylinder-bottom height over the cube top at release (m)
# Reachable part of the table: an annulus about the shoulder's vertical axis (horizontal radius, m;
# azimuth from the x axis, rad, positive to the left), checked point by point with the closed-form IK.
REGION_RADIUS = (0.176, 0.214)
REGION_AZIMUTH = (np.radians(-50.0), np.radians(42.0))
MIN_DISTANCE = 0.07
NO_OVERLAP = CYL_RADIUS + CUBE_SIZE / np.sqrt(2) + 0.002  # centre distance below which the objects may overlap
MAX_DISTANCE = 0.16
JOINT_MARGIN = np.radians(3.0)
#: Lever (m) that turns a yaw into a displacement: a point this far from an object (about the
#: cylinder-cube distance) moves by ``YAW_LEVER * yaw`` when the object's frame turns by ``yaw``.
#: Near-copies jitter yaws by ``spread / YAW_LEVER`` rad, and situation distances weigh yaw with it.
YAW_LEVER = 0.10


def cylinder_z() -> float:
    return TABLE_Z + CYL_HEIGHT / 2


def cube_z() -> float:
    return TABLE_Z + CUBE_SIZE / 2


def grasp_height() -> float:
    """Hand point height when grasping: the cylinder's centre."""
    return cylinder_z()


def release_height() -> float:
    """Hand point height when releasing over the cube (cylinder bottom RELEASE_CLEARANCE above the cube top)."""
    return TABLE_Z + CUBE_SIZE + RELEASE_CLEARANCE + CYL_HEIGHT / 2


@dataclass(eq=False)
class Situation:
    """Initial object poses: centres resting on the table (3,) and yaws (rad)."""

    cylinder: np.ndarray
    cylinder_yaw: float
    cube: np.ndarray
    cube_yaw: float

    def __post_init__(self):
        self.cylinder = as_float_array(self.cylinder, "cylinder position", shape=(3,))
        self.cube = as_float_array(self.cube, "cube position", shape=(3,))
        self.cylinder_yaw = float(as_float_array(self.cylinder_yaw, "cylinder yaw", ndim=0))
        self.cube_yaw = float(as_float_array(self.cube_yaw, "cube yaw", ndim=0))
        for name, pos, z in (("cylinder", self.cylinder, cylinder_z()), ("cube", self.cube, cube_z())):
            if abs(pos[2] - z) > 1e-3:
                raise CuebenchError(f"{name} position: z = {pos[2]:.4f} m, but resting on the table its centre is at "
                                    f"z = {z:.4f} m")

    @classmethod
    def on_table(cls, cylinder_xy, cube_xy, cylinder_yaw=0.0, cube_yaw=0.0) -> "Situation":
        cx = as_float_array(cylinder_xy, "cylinder xy", shape=(2,))
        bx = as_float_array(cube_xy, "cube xy", shape=(2,))
        return cls(np.r_[cx, cylinder_z()], cylinder_yaw, np.r_[bx, cube_z()], cube_yaw)

    def objects(self) -> dict:
        """Object frames as the robot perceives them: ``{"cylinder": (position, yaw), "cube": (position, yaw)}``.

        A cylinder is symmetric about its axis, so vision cannot see its yaw: its frame is
        reported axis-aligned (yaw 0). Only the physics uses ``cylinder_yaw``. (A frame turning
        with an invisible yaw would scramble the hand path in the cylinder frame.)
        """
        return {"cylinder": (self.cylinder.copy(), 0.0), "cube": (self.cube.copy(), self.cube_yaw)}

    def distance(self) -> float:
        return float(np.linalg.norm(self.cylinder[:2] - self.cube[:2]))


def key_points(s: Situation, peak: float = 0.06) -> np.ndarray:
    """Hand points (5, 3) a stacking needs: above the cylinder, at it, lifted, over the midpoint at peak height, release."""
    return _key_points_batch(s.cylinder[None, :2], s.cube[None, :2], peak)[0]


def _polar(xy):
    d = np.asarray(xy)[..., :2] - shoulder_position()[:2]
    return np.hypot(d[..., 0], d[..., 1]), np.arctan2(d[..., 1], d[..., 0])


def reachable_elevations(points, elevations=np.radians(np.arange(0.0, 61.0, 5.0)), margin=JOINT_MARGIN):
    """Elevations (rad) at which every point (m, 3) has a closed-form IK solution ``margin`` inside the ranges."""
    points = np.asarray(points, float)
    el = np.asarray(elevations, float)
    k = len(points)
    # every (elevation, point) pair in one closed-form call: rows are elevation-major
    q, ok = ik.geometric(np.tile(points, (el.size, 1)), np.repeat(el, k), strict=False)
    inside = np.all((q > JOINT_LIMITS[:, 0] + margin) & (q < JOINT_LIMITS[:, 1] - margin), axis=1)
    return el[(ok & inside).reshape(el.size, k).all(axis=1)]


#: Object layouts (cylinder, cube, min_distance) that passed :func:`check_situation` in this process: an
#: episode checks its situation when planning and again when the world resets (the closed-form reach check
#: is not free); a layout that fails is checked, and refused, every time.
_PASSED: OrderedDict = OrderedDict()
_PASSED_SIZE = 4096


def check_situation(s: Situation, min_distance: float = MIN_DISTANCE) -> Situation:
    """Raise :class:`CuebenchError` if the objects overlap, lie off the reachable table area, or cannot be stacked."""
    if not isinstance(s, Situation):
        raise CuebenchError(f"situation: expected a Situation, got {type(s).__name__}")
    key = (s.cylinder.tobytes(), s.cube.tobytes(), float(min_distance))
    if key in _PASSED:
        return s
    _check_layout(s, min_distance)
    _PASSED[key] = None
    if len(_PASSED) > _PASSED_SIZE:
        _PASSED.popitem(last=False)
    return s


def _check_layout(s: Situation, min_distance: float) -> None:
    """:func:`check_situation`'s checks of the object layout (raise on the first that fails)."""
    if s.distance() < min_distance:
        raise CuebenchError(f"situation: objects {s.distance():.3f} m apart, need at least {min_distance:.3f} m")
    r, a = _polar(np.stack([s.cylinder, s.cube]))
    if np.any(r < REGION_RADIUS[0] - 0.01) or np.any(r > REGION_RADIUS[1] + 0.01) or \
            np.any(a < REGION_AZIMUTH[0] - 0.1) or np.any(a > REGION_AZIMUTH[1] + 0.1):
        raise CuebenchError("situation: an object lies outside the arm's reachable table area "
                            f"(radius {REGION_RADIUS[0]:.3f}..{REGION_RADIUS[1]:.3f} m from the shoulder axis)")
    if reachable_elevations(key_points(s), margin=0.0).size == 0:
        raise CuebenchError("situation: the arm cannot reach the grasp, transport and release points "
                            "within the HOAP-3 joint ranges")


def situation_features(situations) -> np.ndarray:
    """Every variable of a situation that enters a frame, in metres: (m, 5) rows
    ``(cylinder x, cylinder y, cube x, cube y, YAW_LEVER * cube yaw)``.

    The cylinder's yaw is left out: vision cannot see it, so its frame is axis-aligned
    (:meth:`Situation.objects`).
    """
    sits = list(situations)
    for s in sits:
        if not isinstance(s, Situation):
            raise CuebenchError(f"situations: expected Situation objects, got {type(s).__name__}")
    if not sits:
        raise CuebenchError("situations: need at least one")
    return np.array([np.r_[s.cylinder[:2], s.cube[:2], YAW_LEVER * s.cube_yaw] for s in sits])


def nearest_distance(situations, demonstrated) -> np.ndarray:
    """Novelty of each situation: Euclidean distance (m) in :func:`situation_features` to the nearest demonstrated one."""
    a, b = situation_features(situations), situation_features(demonstrated)
    return np.min(np.linalg.norm(a[:, None] - b[None], axis=2), axis=1)


def _key_points_batch(cyl_xy, cube_xy, peak: float = 0.06) -> np.ndarray:
    """:func:`key_points` for m layouts at once: (m, 2) xy of each object -> (m, 5, 3)."""
    m = len(cyl_xy)
    top = release_height() + peak
    col = lambda v: np.full((m, 1), v)  # noqa: E731
    g = np.hstack([cyl_xy, col(grasp_height())])
    return np.stack([g + [0, 0, 0.04], g, np.hstack([cyl_xy, col(top - 0.01)]),
                     np.hstack([(cyl_xy + cube_xy) / 2, col(top)]), np.hstack([cube_xy, col(release_height())])], 1)


def _n_elevations(P, margin=JOINT_MARGIN, elevations=np.radians(np.arange(0.0, 61.0, 5.0))) -> np.ndarray:
    """Number of elevations (m,) at which all points of each layout P (m, k, 3) are reachable inside the ranges."""
    m, k, _ = P.shape
    flat = P.reshape(-1, 3)
    count = np.zeros(m, int)
    for psi in elevations:
        q, ok = ik.geometric(flat, np.full(len(flat), psi), strict=False)
        inside = ok & np.all((q > JOINT_LIMITS[:, 0] + margin) & (q < JOINT_LIMITS[:, 1] - margin), axis=1)
        count += inside.reshape(m, k).all(axis=1)
    return count


def sample_situations(n: int, rng, *, min_distance: float = MIN_DISTANCE, max_distance: float = MAX_DISTANCE,
                      center=None, spread=None, yaw_spread=None, max_batches: int = 50) -> list[Situation]:
    """Sample ``n`` stackable situations over the reachable table area (batched rejection sampling).

    Accepted: centre distance within the bounds, both objects in the reachable annulus, and the task's
    key points (:func:`key_points`) reachable at two or more elbow elevations with a 3 deg joint margin.

    Parameters
    ----------
    n : int
    rng : numpy.random.Generator or int seed
    min_distance, max_distance : float
        Bounds on the cylinder-cube centre distance (m).
    center : Situation, optional
        Sample around this situation instead of uniformly over the area (yaws uniform, the cylinder's
        in [-180, 180) and the cube's in [-45, 45) degrees): each object's x and y jittered by
        ``spread`` m and each object's yaw by ``yaw_spread`` rad (normal, independent); used for
        near-copies of one situation (the naive teacher's too-similar demonstrations). Candidates
        failing the rules are redrawn, so near the edge of the reachable area the spread shrinks.
    spread : float, optional
        Standard deviation of the xy jitter (m); default 0.005.
    yaw_spread : float, optional
        Standard deviation of the yaw jitter (rad); default ``spread / YAW_LEVER``.
    """
    if int(n) < 1:
        raise CuebenchError(f"n: need at least 1 situation, got {n}")
    if not (0 < min_distance < max_distance):
        raise CuebenchError(f"min_distance/max_distance: need 0 < min < max, got {min_distance}, {max_distance}")
    spread = 0.005 if spread is None else float(spread)
    yaw_spread = spread / YAW_LEVER if yaw_spread is None else float(yaw_spread)
    if center is not None:
        if not isinstance(center, Situation):
            raise CuebenchError(f"center: expected a Situation, got {type(center).__name__}")
        if not (np.isfinite(spread) and spread >= 0 and np.isfinite(yaw_spread) and yaw_spread >= 0):
            raise CuebenchError(f"spread/yaw_spread: need non-negative numbers, got {spread}, {yaw_spread}")
    rng = np.random.default_rng(rng)
    n = int(n)
    out = []
    for _ in range(max_batches):
        b = max(32, 4 * (n - len(out)))
        yaw = np.column_stack([rng.uniform(-np.pi, np.pi, b), rng.uniform(-np.pi / 4, np.pi / 4, b)])
        if center is None:
            r = rng.uniform(*REGION_RADIUS, (b, 2))
            a = rng.uniform(*REGION_AZIMUTH, (b, 2))
            xy = shoulder_position()[:2] + np.stack([r * np.cos(a), r * np.sin(a)], -1)
        else:
            xy = np.stack([center.cylinder[:2], center.cube[:2]]) + rng.normal(0, spread, (b, 2, 2))
            yaw = np.array([center.cylinder_yaw, center.cube_yaw]) + rng.normal(0, yaw_spread, (b, 2))
        d = np.linalg.norm(xy[:, 0] - xy[:, 1], axis=1)
        rr, aa = _polar(xy)
        good = (d >= min_distance) & (d <= max_distance) & np.all(
            (rr >= REGION_RADIUS[0] - 0.01) & (rr <= REGION_RADIUS[1] + 0.01)
            & (aa >= REGION_AZIMUTH[0] - 0.1) & (aa <= REGION_AZIMUTH[1] + 0.1), axis=1)
        idx = np.flatnonzero(good)
        if idx.size:
            cnt = _n_elevations(_key_points_batch(xy[idx, 0], xy[idx, 1]))
            idx = idx[cnt >= 2]
        for i in idx[: n - len(out)]:
            out.append(Situation.on_table(xy[i, 0], xy[i, 1], yaw[i, 0], yaw[i, 1]))
        if len(out) == n:
            return out
    raise CuebenchError(f"sample_situations: found only {len(out)} of {n} stackable situations "
                        "(region or distance bounds too tight)")



"""Inverse kinematics of the 4-DOF HOAP-3 arm: the paper's two methods (Sec. II-B).

* :func:`geometric` -- closed form from the 3-D hand position plus the elbow
  elevation angle (the paper's method [12]). The elbow angle follows from the
  shoulder-hand distance by the law of cosines; the elbow then lies on a circle
  about the shoulder-hand axis, and the elevation ``psi`` picks the point on it:
  ``psi = 0`` puts the elbow in the vertical plane through the axis, below it;
  ``psi > 0`` swings it outward (to the robot's right for a forward reach, i.e.
  away from the body) and up. Shoulder pitch and roll follow from the upper-arm
  direction ``u = (c1 c2, s2, -s1 c2)``, torsion from the forearm direction.
* :func:`track` -- Jacobian IK with Lagrange optimization (the paper's method
  [10]) along a whole trajectory: at each time step it minimises
  ``|x - FK(q)|^2_{Sigma_x^-1} + |q - q_target|^2_{Wq}``, Gauss-Newton steps with
  the closed form of the weighted least-squares step
  ``dq = dq_j + Wq^-1 J^T (J Wq^-1 J^T + Sigma_x)^-1 (dx - J dq_j)`` (the normal
  equations ``(J^T Sigma_x^-1 J + Wq) dq = J^T Sigma_x^-1 dx + Wq dq_j`` rewritten by the
  push-through identity; Calinon, Guenter & Billard, IEEE Trans. SMC-B 37(2), 2007,
  the paper's reference [10]), warm-started
  from the previous step's solution, joints at their limits locked (active set).
"""
from __future__ import annotations

import numpy as np
from cuebench.models.common.checks import as_float_array, check_spd
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot import hoap3
from cuebench.sim.robot.kinematics import (
    FOREARM,
    JOINT_LIMITS,
    UPPER_ARM,
    arm_frames,
    fk_jac_one,
    shoulder_position,
)

L2, L3 = UPPER_ARM, FOREARM
#: Largest elbow flexion used by the closed form (the manual allows 115 deg).
MAX_FLEX = -JOINT_LIMITS[3, 0]
D_MIN = float(np.sqrt(L2 ** 2 + L3 ** 2 + 2 * L2 * L3 * np.cos(MAX_FLEX)))
D_MAX = L2 + L3
#: A natural elbow elevation (rad): elbow slightly out from the vertical plane.
DEFAULT_ELEVATION = np.radians(20.0)
MAX_STEP = 0.3  # rad, largest joint change per Gauss-Newton iteration of track()


def _axis_basis(r_hat):
    """Unit vectors (n, 3) u, v perpendicular to the shoulder-hand axis: u = downward in the vertical plane, v = u x r."""
    down = np.array([0.0, 0.0, -1.0])
    u = down - (r_hat @ down)[:, None] * r_hat
    nu = np.linalg.norm(u, axis=1)
    # Axis (nearly) vertical: the vertical plane is undefined, use the forward direction instead.
    vert = nu < 1e-6
    if vert.any():
        fwd = np.array([1.0, 0.0, 0.0])
        u[vert] = fwd - (r_hat[vert] @ fwd)[:, None] * r_hat[vert]
        nu[vert] = np.linalg.norm(u[vert], axis=1)
    u /= nu[:, None]
    return u, np.cross(u, r_hat)


def _in_limits(q):
    return np.all((q >= JOINT_LIMITS[:, 0] - 1e-12) & (q <= JOINT_LIMITS[:, 1] + 1e-12), axis=1)


def _with_torsion(q1, q2, q4, fore):
    """Joint vectors (n, 4): torsion from the forearm direction, which in the shoulder-roll frame is (s3 s4, -c4, -c3 s4)."""
    n = q1.shape[0]
    c1, s1, c2, s2 = np.cos(q1), np.sin(q1), np.cos(q2), np.sin(q2)
    R2 = np.stack([np.stack([-c1 * s2, -c1 * c2, s1], -1), np.stack([c2, -s2, np.zeros(n)], -1),
                   np.stack([s1 * s2, s1 * c2, c1], -1)], -2)
    w = np.einsum("nji,nj->ni", R2, fore)
    s4 = np.sin(q4)
    straight = np.abs(s4) < 1e-9  # arm straight: torsion is free, keep 0
    s4s = np.where(straight, -1.0, s4)
    q3 = np.where(straight, 0.0, np.arctan2(w[:, 0] / s4s, -w[:, 2] / s4s))
    return np.stack([q1, q2, q3, q4], -1)


def _arm_angles(r, dist, psi) -> np.ndarray:
    """Joint angles (n, 4) putting the hand at shoulder-relative ``r`` with elbow elevation ``psi``.

    Targets outside the span are pulled onto it (``dist`` clipped); the caller checks the ranges.
    """
    d = np.clip(dist, D_MIN, D_MAX)
    r_hat = r / np.maximum(dist, 1e-12)[:, None]
    # Law of cosines: elbow flexion phi (0 = straight), angle alpha between upper arm and shoulder-hand axis.
    cos_phi = np.clip((d ** 2 - L2 ** 2 - L3 ** 2) / (2 * L2 * L3), -1.0, 1.0)
    q4 = -np.arccos(cos_phi)
    cos_a = np.clip((L2 ** 2 + d ** 2 - L3 ** 2) / (2 * L2 * d), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a ** 2)
    u, v = _axis_basis(r_hat)
    upper = cos_a[:, None] * r_hat + sin_a[:, None] * (np.cos(psi)[:, None] * u + np.sin(psi)[:, None] * v)
    hand = d[:, None] * r_hat
    fore = (hand - L2 * upper) / L3
    q2 = np.arcsin(np.clip(upper[:, 1], -1.0, 1.0))
    q1 = np.arctan2(-upper[:, 2], upper[:, 0])
    q = _with_torsion(q1, q2, q4, fore)
    # The roll range reaches past -90 deg, where (q1 -/+ pi, -pi - q2) gives the same upper arm:
    # use that branch where the main one leaves the ranges and it does not.
    qb = _with_torsion(np.where(q1 > 0, q1 - np.pi, q1 + np.pi), -np.pi - q2, q4, fore)
    use_b = ~_in_limits(q) & _in_limits(qb)
    return np.where(use_b[:, None], qb, q)


def geometric(x, elevation, strict: bool = True):
    """Closed-form IK: hand positions and elbow elevations -> joint angles.

    Parameters
    ----------
    x : array of shape (n, 3) or (3,)
        Hand targets in the base frame (m).
    elevation : array of shape (n,) or scalar
        Elbow elevation angles (rad), see the module docstring.
    strict : bool
        If True, any unreachable target (distance outside the arm's span, or a joint
        outside the manual's ranges) raises :class:`CuebenchError` naming it.

    Returns
    -------
    q : ndarray of shape (n, 4)
        When ``strict`` is True.
    (q, reachable) : tuple of ndarray (n, 4) and bool ndarray (n,)
        When ``strict`` is False. Where ``reachable`` is False, ``q`` is the nearest
        solution: the target is pulled onto the reachable shell along the
        shoulder-hand axis and each joint is clipped to its range (so FK(q) != x).
    """
    x = as_float_array(x, "x", ndim=(1, 2))
    x2 = np.atleast_2d(x)
    if x2.shape[1] != 3:
        raise CuebenchError(f"x: expected shape (N, 3), got {x.shape}")
    n = x2.shape[0]
    psi = as_float_array(elevation, "elevation", ndim=(0, 1))
    psi = np.broadcast_to(psi, (n,)) if psi.ndim == 0 or psi.size == 1 else psi
    if psi.shape != (n,):
        raise CuebenchError(f"elevation: expected shape ({n},), got {psi.shape}")
    r = x2 - shoulder_position()
    dist = np.linalg.norm(r, axis=1)
    in_span = (dist >= D_MIN - 1e-12) & (dist <= D_MAX + 1e-12)
    if strict and not in_span.all():
        i = int(np.argmax(~in_span))
        raise CuebenchError(f"x: target {i} {x2[i].round(4).tolist()} is unreachable: {dist[i]:.4f} m from the shoulder, "
                            f"the arm spans {D_MIN:.4f}..{D_MAX:.4f} m")
    q = _arm_angles(r, dist, psi)
    lo, hi = JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]
    in_lim = _in_limits(q)
    if strict:
        if not in_lim.all():
            i = int(np.argmax(~in_lim))
            raise CuebenchError(f"x: target {i} {x2[i].round(4).tolist()} with elevation {np.degrees(psi[i]):.1f} deg "
                                f"needs joints {np.degrees(q[i]).round(1).tolist()} deg, outside the HOAP-3 ranges")
        return q
    return np.clip(q, lo, hi), in_span & in_lim


def elevation_of(q) -> np.ndarray:
    """Elbow elevation angles (n,) of configurations ``q`` (n, 4); inverse of :func:`geometric`'s ``elevation``.

    A straight arm (elbow on the axis) has no defined elevation and gets 0.
    """
    q = as_float_array(q, "q", shape=(None, 4))
    f = arm_frames(q)
    r = f["hand"] - f["shoulder"]
    r_hat = r / np.linalg.norm(r, axis=1, keepdims=True)
    e = f["elbow"] - f["shoulder"]
    e_perp = e - np.sum(e * r_hat, axis=1, keepdims=True) * r_hat
    u, v = _axis_basis(r_hat)
    return np.arctan2(np.sum(e_perp * v, axis=1), np.sum(e_perp * u, axis=1))


def _solve3(A, b):
    """Solve a 3x3 system by cofactors (the per-step kernel; np.linalg.solve's overhead dominates at this size)."""
    (a, b_, c), (d, e, f), (g, h, i) = A.tolist()
    x, y, z = b.tolist()
    c0, c1, c2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c0 + b_ * c1 + c * c2
    if abs(det) < 1e-300:
        return np.linalg.lstsq(A, b, rcond=None)[0]
    return np.array([c0 * x + (c * h - b_ * i) * y + (b_ * f - c * e) * z,
                     c1 * x + (a * i - c * g) * y + (c * d - a * f) * z,
                     c2 * x + (b_ * g - a * h) * y + (a * e - b_ * d) * z]) / det


def weighted_step(J, dx, dq_j, Wq_inv, Sx):
    """The weighted least-squares step, batched: ``dq_j + Wq^-1 J^T (J Wq^-1 J^T + Sigma_x)^-1 (dx - J dq_j)``.

    Shapes: J (n, 3, 4), dx (n, 3), dq_j (n, 4), Wq_inv (n, 4, 4), Sx (n, 3, 3). Returns (n, 4).
    """
    JW = J @ Wq_inv
    A = JW @ np.swapaxes(J, 1, 2) + Sx
    rhs = dx - np.einsum("nij,nj->ni", J, dq_j)
    return dq_j + np.einsum("nji,nj->ni", JW, np.linalg.solve(A, rhs[..., None])[..., 0])


def _weights(q_weights, n):
    if q_weights is None:
        return np.broadcast_to(np.eye(4), (n, 4, 4))
    w = as_float_array(q_weights, "q_weights")
    if w.shape == (4,):
        w = np.broadcast_to(np.diag(w), (n, 4, 4))
    elif w.shape == (n, 4):
        w = np.einsum("ni,ij->nij", w, np.eye(4))
    elif w.shape == (4, 4):
        w = np.broadcast_to(w, (n, 4, 4))
    elif w.shape != (n, 4, 4):
        raise CuebenchError(f"q_weights: expected shape (4,), ({n}, 4), (4, 4) or ({n}, 4, 4), got {w.shape}")
    if np.any(np.linalg.eigvalsh(0.5 * (w + np.swapaxes(w, 1, 2))) <= 0):
        raise CuebenchError("q_weights: joint weights must be positive (definite)")
    return np.linalg.inv(w)


def track(x_targets, x_covs=None, q_targets=None, q_weights=None, q0=None, *, iters: int = 50,
          tol: float = 1e-10, hard_cov: float = 1e-12):
    """Jacobian IK with Lagrange optimization along a trajectory (the paper's [10]).

    At each time step t, Gauss-Newton iterations minimise
    ``|x_t - FK(q)|^2_{Sigma_t^-1} + |q - q_target_t|^2_{Wq_t}`` with the closed-form step of
    :func:`weighted_step`, starting from the solution at t-1 (``q0`` at t = 0). Joints reaching a
    range limit are clamped there and locked for the rest of that iteration (active set), so
    limits are never violated. The recursion over time is the method itself (warm start), hence
    the loop over steps; each step is a few 3x4 solves.

    Parameters
    ----------
    x_targets : ndarray of shape (n, 3)
        Hand targets (m).
    x_covs : ndarray of shape (n, 3, 3) or None
        Covariance of each hand target; weights are their inverses. None: a hard task
        constraint (``hard_cov`` * I, tiny) so FK(q) = x wherever reachable.
    q_targets : ndarray of shape (n, 4) or None
        Joint-space targets. None: no joint target (the step stays closest to the warm start).
    q_weights : ndarray of shape (4,), (n, 4), (4, 4) or (n, 4, 4), or None (identity)
        Joint-space weights Wq (diagonal or full, positive definite).
    q0 : ndarray of shape (4,) or None
        Start configuration; None: the joint-range centre bent at the elbow.

    Returns
    -------
    q : ndarray of shape (n, 4), inside :data:`cuebench.sim.robot.kinematics.JOINT_LIMITS`.
    """
    X = as_float_array(x_targets, "x_targets", shape=(None, 3), min_rows=1)
    n = X.shape[0]
    if x_covs is None:
        S = np.broadcast_to(hard_cov * np.eye(3), (n, 3, 3))
    else:
        S = check_spd(as_float_array(x_covs, "x_covs", shape=(n, 3, 3)), "x_covs")
    if q_targets is None:
        QT = None
    else:
        QT = as_float_array(q_targets, "q_targets", shape=(n, 4))
    Wi = _weights(q_weights, n)
    lo, hi = JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]
    if q0 is None:
        q0, ok = geometric(X[:1], DEFAULT_ELEVATION, strict=False)
        q = q0[0] if ok[0] else np.array(hoap3.TRACK_START)
    else:
        q = as_float_array(q0, "q0", shape=(4,))
    q = np.clip(q, lo, hi)
    Wi = np.ascontiguousarray(Wi)
    S = np.ascontiguousarray(S)
    out = np.empty((n, 4))
    pure_task = QT is None and x_covs is None  # hard hand constraint only: stop once it is met
    for t in range(n):
        q = _track_step(q, X[t], S[t], Wi[t], None if QT is None else QT[t], pure_task, iters, tol, lo, hi)
        out[t] = q
    return out


def _track_step(q, x_t, s_t, w_t, qt_t, pure_task: bool, iters: int, tol: float, lo, hi) -> np.ndarray:
    """Gauss-Newton iterations of :func:`track` at one time step, from the warm start ``q``."""
    zero = np.zeros(4)
    for _ in range(iters):
        x, J = fk_jac_one(q)
        if pure_task and float(np.sum((x_t - x) ** 2)) < (0.1 * tol) ** 2:
            break
        free = np.ones(4, bool)
        Wf = w_t
        for _lock in range(5):
            # Linearised at q; clamped joints are locked: their rows/cols of Wq^-1 and target steps are zeroed.
            dq_j = zero if qt_t is None else (qt_t - q) * free
            JW = J @ Wf
            dq = dq_j + JW.T @ _solve3(JW @ J.T + s_t, x_t - x - J @ dq_j)
            step = float(np.abs(dq).max())
            if step > MAX_STEP:  # near singular: keep Gauss-Newton local
                dq *= MAX_STEP / step
            q_new = q + dq
            hit = free & ((q_new < lo) | (q_new > hi))
            if not hit.any():
                break
            free &= ~hit
            q = np.where(hit, np.clip(q_new, lo, hi), q)
            x, J = fk_jac_one(q)
            Wf = w_t * np.outer(free, free)
        q = np.clip(q_new, lo, hi)
        if float(dq @ dq) < tol ** 2:
            break
    return q

"""Reproduction of a learned skill in a new situation (Sec. II-B, Figs. 2-3).

From a demonstration set: encode, in each object's frame, (time, hand position
relative to the object) with a GMM (K by BIC), and the robot channels (time,
gripper command, elbow elevation) with another; generalize with GMR; for a new
situation map each frame to the world, fuse by the product of Gaussians, take
the gripper command and the elbow elevation from their GMR, solve IK (the
paper's geometric method with the elevation, or the Jacobian/Lagrange method of
its reference [10]: the fused hand targets weighted by the inverse of their
covariance and the GMR of the demonstrated joint angles, :func:`learn_joint_prior`,
by the inverse of its) and execute in PyBullet, on HOAP-3 or another arm
(:mod:`cuebench.sim.robot.arm`). Priors on the covariances: ``"none"``, ``"alpha"`` (Eq. 3) or
``"scale"``/``"bayes"`` (a Bayesian model's posterior covariance scale).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import xarray as xr
from cuebench.models.common.data import validate_demo_set
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.gmm import GMM
from cuebench.models.mixtures.skill import Generalization, SkillModel
from cuebench.sim.loop.run_cache import memo_fit
from cuebench.sim.robot import ik
from cuebench.sim.robot.arms import get_arm
from cuebench.sim.robot.servo import rate_limit
from cuebench.sim.world.situations import Situation, check_situation
from cuebench.sim.world.stacking import StackingWorld

IK_METHODS = ("geometric", "jacobian")
CHANNELS = ("gripper", "elevation")


def with_elevation(ds: xr.Dataset) -> xr.Dataset:
    """Add the elbow elevation of each demonstrated configuration, ``elevation (demo, time)`` (rad)."""
    if "elevation" in ds:
        return ds
    if "joints" not in ds:
        raise CuebenchError("demonstration set: missing variable 'joints' (needed for the elbow elevation)")
    q = ds["joints"].transpose("demo", "time", "joint").values
    e = ik.elevation_of(q.reshape(-1, 4)).reshape(q.shape[:2])
    return ds.assign(elevation=(("demo", "time"), np.unwrap(e, axis=1)))


def learn(ds: xr.Dataset, *, k_range=range(2, 11), covariance: str = "paper", random_state: int = 0,
          bic_points: float | None = None) -> SkillModel:
    """Fit the object-frame skill model on a demonstration set (at least 2 demonstrations).

    ``bic_points``: effective independent points per demonstration for the BIC
    (:class:`cuebench.models.mixtures.skill.SkillModel`); None is the paper's BIC over all points.
    """
    ds = validate_demo_set(ds, min_demos=2)
    return SkillModel(gmm_fit=memo_fit,
                      k_range=k_range, covariance=covariance, channels=CHANNELS,
                      random_state=random_state, bic_points=bic_points).fit(with_elevation(ds))


@dataclass
class JointPrior:
    """The joint-space constraint of the Jacobian IK: a GMM over (time, joint angles) of the demonstrations."""

    gmm: GMM

    def at(self, times) -> tuple[np.ndarray, np.ndarray]:
        """GMR of the joint angles at ``times`` (T,): means (T, 4) and covariances (T, 4, 4) (rad, rad^2)."""
        t = np.asarray(times, float).reshape(-1, 1)
        return self.gmm.regress(t, [0], [1, 2, 3, 4])


def learn_joint_prior(ds: xr.Dataset, *, k_range=range(2, 11), random_state: int = 0) -> JointPrior:
    """Fit :class:`JointPrior` on the demonstrations' HOAP-3 joint angles (``joints``; K by BIC, as the skill's GMMs)."""
    ds = validate_demo_set(ds, min_demos=2)
    if "joints" not in ds:
        raise CuebenchError("demonstration set: missing variable 'joints' (needed for the joint-space constraint)")
    q = ds["joints"].transpose("demo", "time", "joint").values
    t = ds["time"].values
    X = np.hstack([np.tile(t, q.shape[0])[:, None], q.reshape(-1, q.shape[2])])
    return JointPrior(memo_fit(GMM(k_range, random_state=random_state), X))


@dataclass
class Plan:
    """What the robot will execute: the fused skill, joint trajectory and gripper command."""

    generalization: Generalization
    q: np.ndarray            # (T, n_joints) rad
    gripper: np.ndarray      # (T,) 0 open / 1 closed
    reachable: np.ndarray    # (T,) bool: IK reached the fused target
    ik_error: np.ndarray     # (T,) |FK(q) - target| (m)
    dt: float
    saturated: float         # fraction of steps where the servo velocity limit bound


def plan(model: SkillModel, situation: Situation, *, priors: str = "none", alpha: float = 0.5,
         cov_scale=None, ik_method: str = "geometric", robot: str = "hoap3",
         joint_prior: JointPrior | None = None) -> Plan:
    """Generalize the skill to ``situation`` and solve ``robot``'s IK along the fused path.

    ``joint_prior`` (:func:`learn_joint_prior`) is the joint-space constraint ``ik_method="jacobian"`` needs.
    """
    arm = get_arm(robot)
    if ik_method not in arm.ik_methods:
        raise CuebenchError(f"ik: must be one of {arm.ik_methods} for the {robot} arm, got {ik_method!r}")
    check_situation(situation)
    kind = {"bayes": "scale"}.get(priors, priors)
    g = model.generalize(situation.objects(), priors=kind, alpha=alpha, cov_scale=cov_scale)
    target = g.mean
    joints = None
    if ik_method == "jacobian":
        if joint_prior is None:
            raise CuebenchError("ik: the Jacobian IK needs the joint-space constraint (joint_prior, learn_joint_prior)")
        joints = joint_prior.at(g.times)
    q, ok = arm.solve(target, g.channels, g.cov, ik_method, joints=joints)
    dt = float(g.times[1] - g.times[0])
    q, sat = rate_limit(q, dt, 0.95 * arm.velocity)
    err = np.linalg.norm(arm.forward(q) - target, axis=1)
    grip = (g.channels["gripper"] >= 0.5).astype(float)
    return Plan(g, q, grip, ok & (err < 1e-3), err, dt, sat)


@dataclass
class Result:
    """Outcome of one reproduction (JSON-ready via :meth:`as_dict`)."""

    success: bool
    grasped: bool
    grasp_error: float
    drop_error: float
    reachable_fraction: float
    max_ik_error: float
    saturated_fraction: float
    wall_time: float
    failure: str
    plan: Plan | None = None

    def as_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "plan"}
        for k in ("grasp_error", "drop_error", "max_ik_error"):
            d[k] = None if not np.isfinite(d[k]) else float(d[k])
        return d


def execute(p: Plan, situation: Situation, world: StackingWorld | None = None, robot: str = "hoap3",
            **render) -> tuple:
    """Run a plan in PyBullet; returns (world outcome, failure reason)."""
    own = world is None
    world = world or StackingWorld(robot=robot)
    if world.arm_spec.name != robot:
        raise CuebenchError(f"world: holds the {world.arm_spec.name} arm, the plan is for {robot}")
    try:
        out = world.run_episode(p.q, p.gripper, p.dt, situation, **render)
    finally:
        if own:
            world.close()
    if out.success:
        reason = ""
    elif not out.grasped:
        reason = "missed the grasp"
    elif not np.isfinite(out.drop_error):
        reason = "never released"
    else:
        reason = "did not stack"
    return out, reason


def reproduce(model: SkillModel, situation: Situation, world: StackingWorld | None = None, *,
              priors: str = "none", alpha: float = 0.5, cov_scale=None, ik_method: str = "geometric",
              robot: str = "hoap3", joint_prior: JointPrior | None = None, keep_plan: bool = False,
              **render) -> Result:
    """Plan and execute one reproduction; record success, grasp and drop errors, IK quality."""
    t0 = time.perf_counter()
    p = plan(model, situation, priors=priors, alpha=alpha, cov_scale=cov_scale, ik_method=ik_method, robot=robot,
             joint_prior=joint_prior)
    out, reason = execute(p, situation, world, robot, **render)
    return Result(success=bool(out.success), grasped=bool(out.grasped),
                  grasp_error=float(out.grasp_error), drop_error=float(out.drop_error),
                  reachable_fraction=float(p.reachable.mean()), max_ik_error=float(p.ik_error.max()),
                  saturated_fraction=float(p.saturated),
                  wall_time=time.perf_counter() - t0, failure=reason, plan=p if keep_plan else None)

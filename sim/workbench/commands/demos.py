"""``cuebench demos``: record a demonstration set from the simulated teacher (cuebench.sim.teacher.demonstrator)."""
from __future__ import annotations

from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench.commands._robot_option import add_robot_argument
from cuebench.sim.workbench.commands._teacher_options import add_teacher_arguments, add_voice_argument, teacher_from_args

NAME = "demos"
HELP = "record N stacking demonstrations by the simulated teacher into a NetCDF demonstration set"


def configure(parser) -> None:
    add_teacher_arguments(parser, default="expert")
    add_voice_argument(parser)
    parser.add_argument("--n", type=int, default=6, help="number of demonstrations (default 6)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", required=True, help="output file (.nc)")
    parser.add_argument("--steps", type=int, default=200, help="time steps per demonstration after rescaling (default 200)")
    parser.add_argument("--duration", type=float, default=8.0, help="rescaled duration T in seconds (default 8)")
    parser.add_argument("--sensor-noise", type=float, default=1.0, help="scale of the orientation-sensor errors (default 1)")
    add_robot_argument(parser, "the set is for: the teacher demonstrates on HOAP-3's body (joints), another arm's "
                               "joint angles along each demonstrated hand path (its IK) are added as robot_joints")


def with_robot_joints(ds, robot: str):
    """``ds`` with ``robot_joints (demo, time, robot_joint)``: ``robot``'s IK along each demonstrated hand path.

    Raises :class:`CuebenchError` if a demonstration leaves the arm's reach (IK error over 1 mm).
    """
    import numpy as np
    from cuebench.sim.robot.arms import get_arm

    arm = get_arm(robot)
    hand = ds["hand"].transpose("demo", "time", "space").values
    q = np.empty(hand.shape[:2] + (arm.n_joints,))
    for d, path in enumerate(hand):
        q[d], ok = arm.solve(path, {}, None, arm.ik_methods[0])
        if not ok.all():
            raise CuebenchError(f"--robot: demonstration {d} leaves the {robot} arm's reach")
    out = ds.assign(robot_joints=(("demo", "time", "robot_joint"), q)).assign_coords(robot_joint=list(arm.joint_names))
    out.attrs["robot"] = robot
    return out


def run(args) -> int:
    from cuebench.models.common.data import save_demo_set

    if args.n < 1:
        raise CuebenchError(f"--n: need at least 1 demonstration, got {args.n}")
    if args.n > 1000:
        raise CuebenchError(f"--n: at most 1000 demonstrations, got {args.n}")
    if args.steps < 2:
        raise CuebenchError(f"--steps: need at least 2, got {args.steps}")
    if not args.duration > 0:
        raise CuebenchError(f"--duration: must be positive, got {args.duration}")
    out = Path(args.out)
    if out.suffix != ".nc":
        raise CuebenchError(f"--out: expected a .nc file name, got {out.name!r}")
    if out.exists() and out.is_dir():
        raise CuebenchError(f"--out: {out} is a directory")
    teacher = teacher_from_args(args, seed=args.seed, sensor_noise=args.sensor_noise)
    ds = teacher.demo_set(args.n, n_steps=args.steps, duration=args.duration)
    ds.attrs["voice"] = args.voice   # who narrates when `cuebench cues` hears the set
    if args.robot != "hoap3":
        ds = with_robot_joints(ds, args.robot)
    save_demo_set(ds, out)
    fault = ("" if args.cue_fault == "none" else f", cue fault {args.cue_fault}") + \
        ("" if args.voice == "espeak" else f", {args.voice} voice")
    print(f"wrote {out}: {args.n} demonstrations by the {args.teacher} teacher (seed {args.seed}{fault}), "
          f"{args.steps} steps over {args.duration:g} s" + ("" if args.robot == "hoap3" else f", for the {args.robot}"))
    return 0

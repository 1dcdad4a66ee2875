"""``cuebench evaluate``: teach, then reproduce in new situations and report the success rate."""
from __future__ import annotations

import json
import sys

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench.commands._robot_option import add_robot_argument
from cuebench.sim.workbench.commands._teacher_options import add_teacher_arguments, teacher_from_args

NAME = "evaluate"
HELP = "teach the robot with a simulated teacher and measure stacking success in new situations"


def configure(p):
    add_teacher_arguments(p, default="expert")
    p.add_argument("--demos", type=int, default=6, help="number of demonstrations (>= 2)")
    p.add_argument("--priors", choices=("none", "alpha", "bayes"), default="none",
                   help="cue priors on the covariances: none, Eq. 3 (alpha), or a Bayesian model")
    p.add_argument("--bayes-model", choices=("a", "b", "c", "d"), default=None,
                   help="with --priors bayes: which Bayesian model (default: the best as measured)")
    p.add_argument("--alpha", type=float, default=0.5, help="Eq. 3 weight, in [0, 1)")
    p.add_argument("--situations", type=int, default=100, help="number of new test situations")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--covariance", choices=("paper", "total"), default="paper", help="GMR covariance mode")
    p.add_argument("--bic-points", type=float, default=None,
                   help="select K by the BIC with this many independent points per demonstration "
                        "(default: the paper's BIC over all points)")
    add_robot_argument(p, "that reproduces the skill")
    p.add_argument("--ik", choices=("geometric", "jacobian", "nullspace"), default=None,
                   help="IK: HOAP-3 geometric (default) or jacobian; the Panda nullspace (its only one, default)")
    p.add_argument("--jobs", type=int, default=1, help="parallel worker processes")
    p.add_argument("--scheduler", default=None,
                   help="Dask scheduler address: runs the sweep on that cluster, whose workers run this project's "
                        "code and send results back by pickle, so trust it as much as this machine (default: "
                        "local worker processes, which open no port)")
    p.add_argument("--json", required=True, help="output JSON file (written atomically)")
    p.add_argument("--no-progress", action="store_true")


def _ik_option(robot: str, ik):
    """``--ik`` checked against the arm (None: its first IK)."""
    from cuebench.sim.robot.arms import get_arm

    methods = get_arm(robot).ik_methods
    if ik is None:
        return methods[0]
    if ik not in methods:
        raise CuebenchError(f"--ik: the {robot} arm has {', '.join(methods)}, got {ik!r}")
    return ik


def run(args) -> int:
    from cuebench.models.common.io import write_json
    from cuebench.sim.loop.evaluate import evaluate

    if args.seed < 0:
        raise CuebenchError(f"--seed: must be non-negative, got {args.seed}")
    if args.situations < 1:
        raise CuebenchError(f"--situations: need at least 1, got {args.situations}")
    if args.bayes_model and args.priors != "bayes":
        raise CuebenchError("--bayes-model goes with --priors bayes")
    teacher_from_args(args)  # bad teacher settings fail here, named by option
    ik = _ik_option(args.robot, args.ik)
    if args.bic_points is not None and not args.bic_points >= 1:
        raise CuebenchError(f"--bic-points: need at least 1 independent point per demonstration, got {args.bic_points}")
    res = evaluate(args.teacher, args.demos, args.priors, args.situations, args.seed, alpha=args.alpha,
                   spread=args.spread, cue_reliability=args.cue_reliability, cue_fault=args.cue_fault,
                   bic_points=args.bic_points,
                   covariance=args.covariance, ik_method=ik, robot=args.robot, bayes_model=args.bayes_model, jobs=args.jobs,
                   scheduler=args.scheduler, progress=not args.no_progress and sys.stderr.isatty())
    write_json(res, args.json)
    lo, hi = res["ci95"]
    print(json.dumps({"success_rate": res["success_rate"], "ci95": [round(lo, 3), round(hi, 3)],
                      "situations": res["situations"], "total_s": round(res["timings"]["total_s"], 1)}))
    return 0

"""``cuebench experiment``: conditions compared over many teacher sessions, paired within each session."""
from __future__ import annotations

import json
import sys

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench.commands._robot_option import add_robot_argument
from cuebench.sim.workbench.commands._teacher_options import add_teacher_arguments, add_voice_argument, teacher_from_args

NAME = "experiment"
HELP = "compare conditions over many teacher sessions (paired: same demonstrations and test situations)"


def configure(p):
    add_teacher_arguments(p, default="naive")
    add_voice_argument(p)
    p.add_argument("--demos", type=int, default=5, help="demonstrations per session (>= 2)")
    p.add_argument("--conditions", default="none,alpha,bayes",
                   help="comma-separated: none, alpha, alpha-tuned, bayes, bayes-a..bayes-d, bayes-point, "
                        "bayes-placebo, bayes-gaze, bayes-speech (the paper's method); tpgmm, tpgmm-bayes (TP-GMM/GMR, without and "
                        "with the default Bayesian cue model)")
    p.add_argument("--sessions", type=int, default=20, help="teacher sessions (>= 2)")
    p.add_argument("--situations", type=int, default=20, help="test situations per session (>= 1)")
    p.add_argument("--seed", type=int, default=None,
                   help="base seed; session i's seed derives from it and i (default: the evaluation base seed)")
    p.add_argument("--alpha", type=float, default=0.5, help="Eq. 3 weight of the alpha condition, in [0, 1)")
    add_robot_argument(p, "that reproduces the skill in every condition")
    p.add_argument("--no-cues", action="store_true", help="teacher sessions without cue traces (only 'none' runs)")
    p.add_argument("--cues", default=None,
                   help="comma-separated registered cues the cue conditions learn from (default gaze,speech; e.g. "
                        "gaze,speech,pointing); model (d) uses its calibration for that set")
    p.add_argument("--jobs", type=int, default=1, help="parallel worker processes")
    p.add_argument("--scheduler", default=None,
                   help="Dask scheduler address: runs on that cluster, whose workers run this project's code and "
                        "send results back by pickle, so trust it as much as this machine (default: local "
                        "worker processes, which open no port)")
    p.add_argument("--draws", type=int, default=1000, help="posterior draws per chain of the success model")
    p.add_argument("--out", required=True, help="outcomes, NetCDF (written atomically)")
    p.add_argument("--json", default=None, help="summary with the Bayesian analysis, JSON (written atomically)")
    p.add_argument("--no-progress", action="store_true")


def check_args(args):
    """Every argument checked before anything runs; returns (conditions, base seed)."""
    from cuebench.models.cues.fusion import check_alpha
    from cuebench.sim.loop.experiment import check_design
    from cuebench.sim.loop.protocol import EVALUATION_BASE_SEED, parse_conditions
    check_alpha(args.alpha)
    conditions = parse_conditions(args.conditions, args.alpha)
    if args.cues is not None:
        from dataclasses import replace

        from cuebench.sim.teacher.cue_sources import parse_cues
        if args.no_cues:
            raise CuebenchError("--cues: the sessions have no cue traces with --no-cues")
        try:
            names = parse_cues(args.cues)
            conditions = [replace(c, cues=names) if c.needs_cues else c for c in conditions]
        except CuebenchError as exc:
            raise CuebenchError(f"--cues: {exc}") from None
    seed = EVALUATION_BASE_SEED if args.seed is None else args.seed
    if seed < 0:
        raise CuebenchError(f"--seed: must be non-negative, got {seed}")
    if args.sessions < 2:
        raise CuebenchError(f"--sessions: need at least 2 (the analysis is over sessions), got {args.sessions}")
    if args.situations < 1:
        raise CuebenchError(f"--situations: need at least 1, got {args.situations}")
    if args.jobs < 1:
        raise CuebenchError(f"--jobs: must be >= 1, got {args.jobs}")
    if args.draws < 100:
        raise CuebenchError(f"--draws: need at least 100, got {args.draws}")
    if args.json is not None and len(conditions) < 2:
        raise CuebenchError("--json: the analysis compares conditions; name at least two")
    teacher_from_args(args)   # bad teacher settings fail here, named by option
    check_design(args.teacher, args.demos, conditions, args.sessions, args.situations, cues=not args.no_cues)
    return conditions, seed


def run(args) -> int:
    from cuebench.models.common.io import write_json, write_netcdf
    from cuebench.sim.loop.experiment import summarize
    from cuebench.sim.loop.protocol import run_protocol_experiment

    conditions, seed = check_args(args)
    progress = not args.no_progress
    if progress:
        print(f"experiment: {args.sessions} sessions x {args.situations} situations x {len(conditions)} "
              f"conditions = {args.sessions * args.situations * len(conditions)} episodes", file=sys.stderr)
    ds = run_protocol_experiment(args.teacher, args.demos, conditions, args.sessions, args.situations, seed,
                                 alpha=args.alpha, cues=not args.no_cues, jobs=args.jobs,
                                 scheduler=args.scheduler, progress=progress, spread=args.spread,
                                 cue_reliability=args.cue_reliability, cue_fault=args.cue_fault, robot=args.robot,
                                 voice=args.voice)
    summary = summarize(ds, draws=args.draws, seed=seed) if args.json else None
    write_netcdf(ds, args.out)
    if summary is not None:
        write_json(summary, args.json)
        if not summary["diagnostics"]["converged"]:
            print("cuebench: warning: the success model did not converge (see diagnostics); "
                  "its intervals are not to be used", file=sys.stderr)
    rates = {str(c): round(float(ds["success"].sel(condition=c).mean()), 3) for c in ds["condition"].values}
    print(json.dumps({"success_rate": rates, "sessions": int(args.sessions), "situations": int(args.situations)}))
    return 0

"""``cuebench analyze``: the statistical study of a session without physics (BIC, GMR envelopes, cues, held-out comparison)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench.commands._limits import SET, add_limit_options, limits_from_args

NAME = "analyze"
HELP = ("statistical study of a demonstration set without physics: K by BIC, GMR envelopes per object frame, "
        "cue traces, held-out comparison of the cue models; one HTML page and a JSON")


def configure(p) -> None:
    # Defaults (None) are the fast settings of cuebench.sim.workbench.analyze.FAST, resolved in run()
    # so that building the parser does not import the study.
    p.add_argument("demos", type=Path, metavar="SET.nc", help="demonstration set (>= 3 demonstrations), e.g. from 'cuebench import'")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for analysis.html and analysis.json")
    p.add_argument("--calibration", type=Path, action="append", default=[], metavar="FILE",
                   help="calibration file (a CuePrior JSON enables '(a) calibrated', a ShapePrior JSON '(d) shape'); repeatable")
    p.add_argument("--k-max", type=int, default=None, help="largest K for BIC (default 6)")
    p.add_argument("--draws", type=int, default=None, help="NUTS draws per chain (default 1200)")
    p.add_argument("--tune", type=int, default=None, help="NUTS tuning steps (default 600)")
    p.add_argument("--chains", type=int, default=None, help="NUTS chains (default 2)")
    p.add_argument("--stride", type=int, default=None, help="the comparison uses every STRIDE-th time step (default 2)")
    p.add_argument("--no-nuts", action="store_true", help="skip the NUTS-fitted Bayesian rows")
    p.add_argument("--seed", type=int, default=0)
    add_limit_options(p, SET)


def run(args) -> int:
    from cuebench.models.common.data import cue_names, load_demo_set
    from cuebench.sim.workbench.analyze import FAST, analyze, load_calibrations, write_analysis

    for name in FAST:
        if getattr(args, name) is None:
            setattr(args, name, FAST[name])
    for name in ("draws", "tune", "chains"):
        if getattr(args, name) < 1:
            raise CuebenchError(f"--{name}: need at least 1, got {getattr(args, name)}")
    if args.out.exists() and not args.out.is_dir():
        raise CuebenchError(f"--out: {args.out} is not a folder")
    t0 = time.perf_counter()

    def progress(msg):
        print(f"analyze [{time.perf_counter() - t0:5.0f} s] {msg}", file=sys.stderr, flush=True)

    ds = load_demo_set(args.demos, min_demos=3, limits=limits_from_args(args))
    calibrations = load_calibrations(args.calibration)
    if not cue_names(ds):
        from cuebench.sim.teacher.cues import annotate

        progress("no cue traces in the set: annotating (as 'cuebench cues' does)")
        ds = annotate(ds, seed=args.seed)
        progress(f"p_speech from the {ds.attrs['speech_source']}")
    result = analyze(ds, k_max=args.k_max, draws=args.draws, tune=args.tune, chains=args.chains,
                     nuts=not args.no_nuts, calibrations=calibrations, seed=args.seed, progress=progress,
                     stride=args.stride)
    result["seconds"] = round(time.perf_counter() - t0, 1)
    page, numbers = write_analysis(result, args.out, title=f"cuebench analysis of {args.demos.name}")
    progress("done")
    ks = ", ".join(f"{o} {b['k']}" for o, b in result["bic"].items())
    print(f"wrote {page} and {numbers}: best usable model {result['best_model']!r}, K per frame {ks} "
          f"({result['seconds']} s)")
    return 0

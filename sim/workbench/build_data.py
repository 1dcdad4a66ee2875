"""Build the derived data under ``processed/``: ``python -m cuebench.sim.workbench.build_data [NAME ...]``.

:data:`BUILDERS` lists every derivative (:class:`cuebench.sim.derived.Derived`):
the real-voice speech corpus, its leave-one-speaker-out evaluation, the real-voice speech detector and its calibration, the default speech detector, the two cross-session calibrations of the
Bayesian cue models, the report's population experiments (with study 06's real-voice arm) and study 10's peer experiment. A file that is present, readable and keyed by the
current inputs is left alone, so a second run is instant; a missing, stale
(its inputs changed) or unreadable one is rebuilt with one line saying why;
``--force`` rebuilds. ``--list`` shows each file and its state.

Exit status 0 when every selected derivative is current, 1 when a build
failed (one line per failure), 2 for bad arguments.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.derived import Derived, ensure, stale_reason
from cuebench.sim.loop.bayes_priors import CUE_PRIOR, SHAPE_PRIOR, shape_prior_for
from cuebench.sim.loop.peer_experiments import PEER_EXPERIMENT
from cuebench.sim.loop.population_experiments import EXPERT_EXPERIMENT, NAIVE_EXPERIMENT, PANDA_COMPARISON
from cuebench.sim.loop.posterior_value import POSTERIOR_VALUE_EXPERIMENT
from cuebench.sim.loop.robustness import ROBUSTNESS_EXPERIMENT
from cuebench.sim.loop.voice_experiment import VOICE_EXPERIMENT
from cuebench.sim.teacher.detector import CALIBRATION, DETECTOR, PAPER_DETECTOR
from cuebench.sim.teacher.real_corpus import REAL_CORPUS
from cuebench.sim.teacher.speech_eval import LOSO
from cuebench.sim.workbench.where_cues import CUE_SETS

# Order is build order in the report: what the population experiments need (the default detector builds the
# real-voice corpus and its calibration on the way), the experiments (they unblock studies 04-06), then the
# calibration of model (c) (study 05) and the speech evaluation (study 03). The peer experiment (study 10) is
# built at the size CUEBENCH_FULL selects (cuebench.sim.loop.peer_experiments), as are study 07's robustness
# experiment (cuebench.sim.loop.robustness), its posterior-value experiment (cuebench.sim.loop.posterior_value)
# and study 06's real-voice arm (cuebench.sim.loop.voice_experiment).
# Model (d) with the cue sets study 08 compares has a calibration per set (cuebench.sim.workbench.where_cues.CUE_SETS).
BUILDERS: tuple[Derived, ...] = (DETECTOR, SHAPE_PRIOR, NAIVE_EXPERIMENT, EXPERT_EXPERIMENT, VOICE_EXPERIMENT,
                                 PANDA_COMPARISON, PEER_EXPERIMENT, ROBUSTNESS_EXPERIMENT,
                                 POSTERIOR_VALUE_EXPERIMENT, CUE_PRIOR, REAL_CORPUS, LOSO, CALIBRATION,
                                 PAPER_DETECTOR,
                                 *(shape_prior_for(c) for c in CUE_SETS.values() if shape_prior_for(c) is not SHAPE_PRIOR))


@dataclass
class Outcome:
    builder: Derived
    status: str       # "present" | "built" | "failed"
    message: str = ""
    wall_s: float = 0.0


def build_one(builder: Derived, force: bool = False, say=None) -> Outcome:
    """Make one derivative current (or rebuild it with ``force``); never raises for build errors."""
    if not force and stale_reason(builder) is None:
        return Outcome(builder, "present")
    t0 = time.perf_counter()
    try:
        ensure(builder, force=force, say=say)
    except CuebenchError as exc:
        return Outcome(builder, "failed", str(exc).splitlines()[0], time.perf_counter() - t0)
    return Outcome(builder, "built", "", time.perf_counter() - t0)


def select(names=None, builders=None) -> list[Derived]:
    """The registered derivatives named (default: all); unknown names are an error."""
    builders = BUILDERS if builders is None else builders
    known = {b.name: b for b in builders}
    unknown = [n for n in names or () if n not in known]
    if unknown:
        raise CuebenchError(f"unknown derivative {unknown[0]!r}; known: {', '.join(known)}")
    return [known[n] for n in names] if names else list(builders)


def build_all(names=None, force: bool = False, builders=None, say=print) -> list[Outcome]:
    """Build the selected derivatives; one line per derivative."""
    out = []
    for b in select(names, builders):
        o = build_one(b, force=force, say=say)
        out.append(o)
        detail = {"present": "present", "built": f"built in {o.wall_s:.1f} s",
                  "failed": f"FAILED ({o.message})"}[o.status]
        say(f"data: {b.name} -> {b.path}: {detail}")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cuebench.sim.workbench.build_data",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="derivatives to build (default: all)")
    parser.add_argument("--force", action="store_true", help="rebuild even when current")
    parser.add_argument("--list", action="store_true", help="list the derivatives and their state, and exit")
    args = parser.parse_args(argv)
    from cuebench.sim.workbench import pytensor_blas
    pytensor_blas.configure()   # the calibrations sample with PyMC: link PyTensor to scipy's OpenBLAS
    if args.list:
        for b in BUILDERS:
            print(f"{b.name}\t{b.path}\t{stale_reason(b) or 'current'}\t{b.description}")
        return 0
    say = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    try:
        outcomes = build_all(args.names or None, force=args.force, say=say)
    except CuebenchError as exc:
        print(f"data: error: {exc}", file=sys.stderr)
        return 2
    failed = [o for o in outcomes if o.status == "failed"]
    if failed:
        say(f"data: {len(failed)} derivative(s) failed: "
            + "; ".join(f"{o.builder.name} ({o.message})" for o in failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

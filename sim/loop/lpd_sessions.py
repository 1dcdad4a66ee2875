"""Study 05's held-out comparison session by session, for the renormalised model (d).

"(d) renormalised" (:class:`cuebench.models.bayesian.bayes_compare.RenormalisedShapeFitted`) reproduces
(d)'s fused path; its one free number, the common variance factor, is chosen on development
sessions (:data:`cuebench.sim.loop.protocol.DEVELOPMENT_SEEDS`) and the comparison is reported on
evaluation sessions (:func:`cuebench.sim.loop.experiment.session_seeds` of
:data:`cuebench.sim.loop.protocol.EVALUATION_BASE_SEED`), which are disjoint from them.
``python -m cuebench.sim.loop.lpd_sessions`` recomputes both and writes them as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys

from cuebench.models.bayesian.bayes_compare import common_scale_statistics, compare_models, session_arrays
from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json
from cuebench.sim.loop.experiment import session_seeds
from cuebench.sim.loop.protocol import DEVELOPMENT_SEEDS, EVALUATION_BASE_SEED, TUNING_CELL
from cuebench.sim.teacher.sessions import session_demos

#: Models compared on every evaluation session ("(a) calibrated" and "alpha estimated" are left out:
#: a NUTS fit per fold each, and neither leads study 05's comparison).
SESSION_MODELS = ("no cues", "no cues, widened", "alpha 0.5", "(a) generic", "(b) NIW", "(d) shape", "(d) renormalised")


def _arrays(seed: int) -> dict:
    ds = session_demos(TUNING_CELL["teacher"], TUNING_CELL["n_demos"], int(seed), cues=True)
    return session_arrays(ds)


def choose_common_scale(seeds=DEVELOPMENT_SEEDS[:4], shape_prior=None, rule: str = "precision",
                        model: str = "(d) renormalised") -> dict:
    """The maximum-likelihood constant factor of ``model`` ("(d) renormalised" or "no cues, widened"),
    pooled over the sessions' LODO folds."""
    from cuebench.sim.loop.bayes_priors import ensure_shape_prior

    prior = shape_prior if shape_prior is not None else ensure_shape_prior()
    per = {}
    for s in seeds:
        a = _arrays(s)
        per[int(s)] = common_scale_statistics(a["x"], a["time"], a["cue"], a["traces"], prior, rule,
                                              seed=int(s), model=model)
    kappa = sum(v["sum_q"] for v in per.values()) / sum(v["n_coordinates"] for v in per.values())
    return {"model": model, "kappa": kappa, "rule": rule, "sessions": [int(s) for s in seeds],
            "per_session": {s: v["kappa"] for s, v in per.items()}}


def compare_sessions(seeds, models=SESSION_MODELS, shape_prior=None, fit_kwargs=None, **kwargs) -> list[dict]:
    """:func:`cuebench.models.bayesian.bayes_compare.compare_models` (LODO) on each session; rows carry ``session``."""
    from cuebench.sim.loop.bayes_priors import ensure_shape_prior

    prior = shape_prior if shape_prior is not None else ensure_shape_prior()
    out = []
    for s in seeds:
        a = _arrays(s)
        rows = compare_models(a["x"], a["time"], a["cue"], models=models, traces=a["traces"],
                              shape_prior=prior, seed=int(s), fit_kwargs=fit_kwargs, **kwargs)
        out.extend({"session": int(s), **r} for r in rows)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m cuebench.sim.loop.lpd_sessions",
                                description="choose the renormalised model (d)'s common factor on development "
                                            "sessions and compare held-out lpd on evaluation sessions")
    p.add_argument("--only", choices=("scale", "evaluate"), default=None)
    p.add_argument("--development", type=int, default=4,
                   help=f"first N of {len(DEVELOPMENT_SEEDS)} development sessions")
    p.add_argument("--sessions", type=int, default=4, help="evaluation sessions")
    p.add_argument("--kappa", type=float, default=None, help="common factor to evaluate (default: the one chosen)")
    p.add_argument("--out", required=True, help="JSON file to write")
    a = p.parse_args(argv)
    try:
        if not 1 <= a.development <= len(DEVELOPMENT_SEEDS) or a.sessions < 1:
            raise CuebenchError(f"--development: 1 to {len(DEVELOPMENT_SEEDS)}; --sessions: at least 1")
        out = {}
        if a.only in (None, "scale"):
            out["scale"] = choose_common_scale(DEVELOPMENT_SEEDS[:a.development])
            out["widened_scale"] = choose_common_scale(DEVELOPMENT_SEEDS[:a.development], model="no cues, widened")
            print(json.dumps({"scale": out["scale"], "widened_scale": out["widened_scale"]}), flush=True)
        if a.only in (None, "evaluate"):
            kappa = a.kappa if a.kappa is not None else out.get("scale", {}).get("kappa")
            kw = {} if kappa is None else {"common_scale": float(kappa)}
            if "widened_scale" in out:
                kw["widened_scale"] = float(out["widened_scale"]["kappa"])
            out["evaluate"] = compare_sessions(session_seeds(EVALUATION_BASE_SEED, a.sessions),
                                               fit_kwargs={"draws": 500, "tune": 500}, **kw)
        write_json(out, a.out)
    except CuebenchError as exc:
        print(f"cuebench: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Hyperparameters of the movement-primitive baselines, chosen on development sessions only.

``python -m cuebench.sim.loop.primitive_tuning`` learns every baseline of
:mod:`cuebench.models.mixtures.primitives` at every point of its grid (:data:`GRIDS`) from the
demonstrations of development sessions (:data:`cuebench.sim.loop.protocol.DEVELOPMENT_SEEDS`),
reproduces each in the session's test situations with :func:`cuebench.sim.loop.reproduce.reproduce`
(the same IK, servo, physics and success rule as the paper's method, which runs beside them as
``paper-none``), and picks per baseline the grid point with the highest pooled success; ties go to
the earliest grid point (fewer basis functions, more regularisation first). It prints JSON.
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys

import numpy as np
from cuebench.models.common.errors import CuebenchError
from cuebench.models.mixtures.primitives import make_skill
from cuebench.sim.loop.evaluate import run_situations
from cuebench.sim.loop.protocol import DEVELOPMENT_SEEDS
from cuebench.sim.loop.reproduce import learn, with_elevation
from cuebench.sim.teacher.sessions import new_situations, seeds, session_demos

def _grid(**axes):
    keys = list(axes)
    return tuple(dict(zip(keys, v)) for v in itertools.product(*axes.values()))


_VIA_GRID = (_grid(n_basis=(5, 7), ridge=(1.0, 1e-2, 1e-4))
             + _grid(n_basis=(10, 20, 30), ridge=(1.0, 1e-1, 1e-2, 1e-4)))
#: Candidate hyperparameters per baseline, earliest first on ties (fewer basis functions, more
#: regularisation, smooth scaling first). The ridge (m^2) is added to the covariance of the weights
#: (``promp-via``, ``promp-oracle``) or of (poses, weights) (``promp``). The grids were widened once
#: where the first grid's best point lay on its edge (via-point ProMP: 5 and 7 basis functions;
#: DMP: 3 and 4).
GRIDS = {
    "promp": _grid(n_basis=(10, 20, 30), ridge=(1e-4, 1e-6, 1e-8, 1e-10)),
    "promp-via": _VIA_GRID,
    "promp-oracle": _VIA_GRID,
    "dmp": (_grid(n_basis=(3, 4), smooth_scaling=(True,))
            + _grid(n_basis=(5, 10, 20, 30, 50, 80), smooth_scaling=(True, False))),
}


def _label(name, hyper):
    return name + "".join(f" {k}={v:g}" if not isinstance(v, bool) else f" {k}={v}" for k, v in hyper.items())


def _session(teacher, seed, n_demos, n_situations):
    ds = with_elevation(session_demos(teacher, n_demos, seed, cues=False))
    return ds, new_situations(n_situations, seed)


def _diagnostics(ds) -> dict:
    """What the demonstrations let a learner see: the learned attachment and the context's spread."""
    via = make_skill("promp-via").fit(ds)
    spread = {o: float(np.linalg.norm(ds[f"position_{o}"].values[:, :2].std(0))) for o in via.objects_}
    return {"attachment": {e: a.obj for e, a in via.attachments_.items()}, "object_xy_std_m": spread}


def tune(teachers=("naive", "expert"), n_sessions: int = 3, n_situations: int = 5, n_demos: int = 5,
         skills=tuple(GRIDS), jobs: int = 1, first: int = 0, grids: dict | None = None) -> dict:
    """Pooled success of every grid point of every baseline on development sessions, and the choices.

    Sessions ``first .. first + n_sessions - 1`` of :data:`DEVELOPMENT_SEEDS` per teacher; ``grids``
    (default :data:`GRIDS`) maps a baseline to its candidate hyperparameters.
    """
    grids = GRIDS if grids is None else grids
    if not (0 <= int(first) and 1 <= int(n_sessions) and first + n_sessions <= len(DEVELOPMENT_SEEDS)):
        raise CuebenchError(f"sessions: {n_sessions} from index {first} do not fit in the "
                            f"{len(DEVELOPMENT_SEEDS)} development sessions")
    unknown = [s for s in skills if s not in grids]
    if unknown:
        raise CuebenchError(f"skills: unknown {unknown}; known: {', '.join(grids)}")
    outcomes, sessions = {}, []
    for teacher in teachers:
        for seed in DEVELOPMENT_SEEDS[first:first + n_sessions]:
            ds, sits = _session(teacher, seed, n_demos, n_situations)
            sessions.append({"teacher": teacher, "seed": seed, **_diagnostics(ds)})
            runs = [("paper-none", learn(ds, random_state=seeds(seed)["model"] % (2 ** 31)))]
            runs += [(_label(s, h), make_skill(s, **h).fit(ds)) for s in skills for h in grids[s]]
            for label, model in runs:
                res = run_situations(model, sits, {}, jobs=jobs)
                outcomes.setdefault(label, {}).setdefault(teacher, []).extend(bool(r["success"]) for r in res)
            print(json.dumps(sessions[-1]), file=sys.stderr, flush=True)
    rates = {k: {t: float(np.mean(v)) for t, v in per.items()} | {"pooled": float(np.mean(sum(per.values(), [])))}
             for k, per in outcomes.items()}
    chosen = {}
    for s in skills:
        labels = [_label(s, h) for h in grids[s]]
        best = max(rates[lab]["pooled"] for lab in labels)
        chosen[s] = dict(grids[s][labels.index(next(lab for lab in labels if rates[lab]["pooled"] == best))])
    return {"rates": rates, "chosen": chosen, "sessions": sessions, "n_situations": int(n_situations),
            "n_demos": int(n_demos)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m cuebench.sim.loop.primitive_tuning",
                                description="choose the ProMP/DMP baselines' hyperparameters on development sessions")
    p.add_argument("--teachers", default="naive,expert")
    p.add_argument("--sessions", type=int, default=3)
    p.add_argument("--first", type=int, default=0, help="index of the first development session used")
    p.add_argument("--situations", type=int, default=5)
    p.add_argument("--demos", type=int, default=5)
    p.add_argument("--skills", default=",".join(GRIDS))
    p.add_argument("--jobs", type=int, default=1)
    a = p.parse_args(argv)
    try:
        out = tune(tuple(t.strip() for t in a.teachers.split(",")), a.sessions, a.situations, a.demos,
                   tuple(s.strip() for s in a.skills.split(",")), a.jobs, a.first)
    except CuebenchError as exc:
        print(f"cuebench: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

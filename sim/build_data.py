"""Build the derived data in ``data/processed/`` from ``data/raw/``: ``python -m sim.build_data``.

A registry (:data:`BUILDERS`) names each derivative, the file it produces and
the callable that produces it (``"package.module:function"``). A target that
exists is left alone without importing its builder, so a second run is
instant; ``--force`` rebuilds. Builders write their files atomically
(``models.io``).

A builder whose module or function does not exist (yet) is *skipped* with a
message saying so; the command still succeeds, and the notebooks needing that
file will fail clearly. A builder that raises, or returns without creating its
target, makes the command print one line per failure and exit with status 1.

To add a derivative, append a :class:`Builder` to :data:`BUILDERS`. The
callable is called with ``path=<absolute target>`` when it takes a ``path``
argument, and with ``force=True`` on ``--force`` when it takes ``force``
(otherwise the old target is removed first).
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from models.errors import CuebenchError

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Builder:
    """One derivative: ``name``, ``target`` (relative to the repo), ``func`` (``"module:callable"``)."""
    name: str
    target: str
    func: str
    description: str = ""


BUILDERS: tuple[Builder, ...] = (
    Builder("speech_detector", "data/processed/speech_detector.npz",
            "models.prosody:ensure_default_detector",
            "Table III speech detector (HMMs of attentional / neutral pitch) trained on data/raw/speech"),
    Builder("shape_prior", "data/processed/shape_prior.json", "sim.bayes_priors:ensure_shape_prior",
            "model (d): cue-tightness relation learned across 6 expert sessions (PyMC NUTS)"),
    Builder("cue_prior", "data/processed/cue_prior.json", "sim.bayes_priors:ensure_calibration",
            "model (c): residual cue coefficient calibrated across 3 expert sessions (PyMC NUTS)"),
)


@dataclass
class Outcome:
    builder: Builder
    status: str       # "present" | "built" | "skipped" | "failed"
    message: str = ""
    wall_s: float = 0.0


def _resolve(builder: Builder):
    mod_name, _, attr = builder.func.partition(":")
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        if exc.name and (mod_name == exc.name or mod_name.startswith(exc.name + ".")):
            return None, f"module {mod_name} does not exist yet"
        raise
    fn = getattr(mod, attr, None)
    if not callable(fn):
        return None, f"{mod_name} has no function {attr}() yet"
    return fn, ""


def build_one(builder: Builder, root=ROOT, force: bool = False) -> Outcome:
    """Make one target if it is missing (or ``force``); never raises for builder errors."""
    target = Path(root) / builder.target
    if target.exists() and not force:
        return Outcome(builder, "present")
    t0 = time.perf_counter()
    try:
        fn, why = _resolve(builder)
        if fn is None:
            return Outcome(builder, "skipped", why)
        params = inspect.signature(fn).parameters
        kwargs = {}
        if "path" in params:
            kwargs["path"] = target
        if force:
            if "force" in params:
                kwargs["force"] = True
            elif target.is_dir():
                shutil.rmtree(target)
            else:
                target.unlink(missing_ok=True)
        fn(**kwargs)
    except Exception as exc:  # reported as this builder's failure, the others still run
        msg = f"{type(exc).__name__}: {exc}".splitlines()[0]
        return Outcome(builder, "failed", msg, time.perf_counter() - t0)
    wall = time.perf_counter() - t0
    if not target.exists():
        return Outcome(builder, "failed", f"{builder.func} returned without creating {builder.target}", wall)
    return Outcome(builder, "built", "", wall)


def build_all(names=None, root=ROOT, force: bool = False, builders=BUILDERS, say=print) -> list[Outcome]:
    """Build the selected (default: all) registered derivatives; one line per builder."""
    known = {b.name: b for b in builders}
    if names:
        unknown = [n for n in names if n not in known]
        if unknown:
            raise CuebenchError(f"unknown derivative {unknown[0]!r}; known: {', '.join(known)}")
        builders = [known[n] for n in names]
    out = []
    for b in builders:
        o = build_one(b, root=root, force=force)
        out.append(o)
        detail = {"present": "present", "built": f"built in {o.wall_s:.1f} s",
                  "skipped": f"SKIPPED ({o.message})", "failed": f"FAILED ({o.message})"}[o.status]
        say(f"data: {b.name} -> {b.target}: {detail}")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.build_data", description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="derivatives to build (default: all)")
    parser.add_argument("--force", action="store_true", help="rebuild even when the target exists")
    parser.add_argument("--list", action="store_true", help="list the registry and exit")
    args = parser.parse_args(argv)
    if args.list:
        for b in BUILDERS:
            state = "present" if (ROOT / b.target).exists() else "missing"
            print(f"{b.name}\t{b.target}\t{b.func}\t{state}\t{b.description}")
        return 0
    say = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    try:
        outcomes = build_all(args.names or None, force=args.force, say=say)
    except CuebenchError as exc:
        print(f"data: error: {exc}", file=sys.stderr)
        return 2
    skipped = [o.builder.name for o in outcomes if o.status == "skipped"]
    failed = [o for o in outcomes if o.status == "failed"]
    if skipped:
        say(f"data: skipped (builder not available yet): {', '.join(skipped)}")
    if failed:
        say(f"data: {len(failed)} derivative(s) failed: "
            + "; ".join(f"{o.builder.name} ({o.message})" for o in failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

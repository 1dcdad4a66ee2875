"""Expected wall times of the report's tasks, for the scheduler's longest-chain-first order.

Per task (a study ``NN_name`` or a derived-data build), in this order: its wall time in the last
run's ``<out>/run.json``; else its entry in ``notebooks/expected_times.json``, a generated file
committed beside the notebooks so that a fresh clone's first report is ordered well too; else a
default (:data:`DEFAULT_STUDY_S` for a study, the builder's
:attr:`cuebench.sim.derived.Derived.expected_s` for data).

``python -m cuebench.sim.workbench.report.expected_times [--run reports/run.json] [--notebooks DIR]``
rewrites the file from a run's ``run.json`` (entries of tasks the run did not finish are kept).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import write_json
from cuebench.sim.paths import REPO

#: The generated file's name, in the notebooks directory.
FILE_NAME = "expected_times.json"

#: Expected seconds of a study that neither the last run nor the committed file knows.
DEFAULT_STUDY_S = 60.0

_ABOUT = ("Expected wall time (s) of each study and derived-data build, read by the report's scheduler "
          "when reports/run.json has none. Generated: python -m cuebench.sim.workbench.report.expected_times")


def _seconds(value) -> float | None:
    """``value`` as a positive finite number of seconds, or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) and value > 0 else None


def _named_times(pairs) -> dict[str, float]:
    return {name: s for name, s in ((n, _seconds(v)) for n, v in pairs) if isinstance(name, str) and s is not None}


def _finished(run_json) -> tuple[dict[str, float], dict[str, float]]:
    """Wall times (s) of the data builds with status "built" and the studies with status "ok" in a run.

    A missing, unreadable or malformed file gives two empty dicts, as do entries without a
    positive ``wall_s``.
    """
    try:
        last = json.loads(Path(run_json).read_text(encoding="utf-8"))
        builds = last.get("meta", {}).get("data_builds", [])
        data = _named_times((d.get("name"), d.get("wall_s")) for d in builds if d.get("status") == "built")
        ran = _named_times((r.get("study"), r.get("wall_s")) for r in last.get("studies", [])
                           if r.get("status") == "ok")
    except (OSError, ValueError, AttributeError, TypeError):
        return {}, {}
    return data, ran


def last_run_times(run_json) -> dict[str, float]:
    """Wall time (s) per task that finished in the run recorded by ``run_json`` (``{}`` when none did)."""
    data, ran = _finished(run_json)
    return {**data, **ran}


def committed_times(notebooks_dir) -> dict[str, float]:
    """Expected wall time (s) per task from ``notebooks_dir/expected_times.json`` (``{}`` if absent).

    Raises
    ------
    CuebenchError
        The file exists but is not the generated format (a JSON object with "studies" and "data"
        objects of positive numbers).
    """
    path = Path(notebooks_dir) / FILE_NAME
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        sections = [doc["studies"], doc["data"]]
        if not all(isinstance(s, dict) for s in sections):
            raise TypeError("sections are not objects")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CuebenchError(f"{path}: not an expected-times file ({exc}); regenerate it with "
                            "python -m cuebench.sim.workbench.report.expected_times") from None
    times = {}
    for section in sections:
        times.update(_named_times(section.items()))
    return times


def expected_times(notebooks_dir, run_json) -> dict[str, float]:
    """Expected wall time (s) per task name: the last run's where it has one, else the committed file's.

    Tasks in neither are absent; the scheduler gives them their default.
    """
    return {**committed_times(notebooks_dir), **last_run_times(run_json)}


def write_expected_times(run_json, notebooks_dir) -> Path:
    """Rewrite ``notebooks_dir/expected_times.json`` with the finished tasks of the run in ``run_json``.

    Entries for tasks the run did not finish are kept from the file as it was, except studies whose
    notebook no longer exists. Times are rounded to 0.1 s. Returns the file's path.

    Raises
    ------
    CuebenchError
        ``run_json`` records no finished task (missing, unreadable, or nothing ran to the end).
    """
    run_json, notebooks_dir = Path(run_json), Path(notebooks_dir)
    data, ran = _finished(run_json)
    if not data and not ran:
        raise CuebenchError(f"{run_json}: no finished study or data build recorded (run the report first)")
    path = notebooks_dir / FILE_NAME
    committed_times(notebooks_dir)   # refuses a malformed file before it is overwritten
    old = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {"studies": {}, "data": {}}
    notebooks = {p.stem for p in notebooks_dir.glob("[0-9][0-9]_*.py")}
    studies = {k: v for k, v in old["studies"].items() if k in notebooks} | {k: round(s, 1) for k, s in ran.items()}
    data = {**old["data"], **{k: round(s, 1) for k, s in data.items()}}
    write_json({"about": _ABOUT, "studies": dict(sorted(studies.items())), "data": dict(sorted(data.items()))},
               path)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cuebench.sim.workbench.report.expected_times",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--run", default=str(REPO / "reports" / "run.json"),
                        help="the run's run.json (default: <repo>/reports/run.json)")
    parser.add_argument("--notebooks", default=str(REPO / "notebooks"),
                        help="directory of the study notebooks (default: <repo>/notebooks)")
    args = parser.parse_args(argv)
    try:
        path = write_expected_times(args.run, args.notebooks)
    except CuebenchError as exc:
        print(f"expected_times: error: {exc}", file=sys.stderr)
        return 2
    print(f"expected_times: wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

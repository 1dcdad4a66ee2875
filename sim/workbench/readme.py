"""Write the README's results table from the last report: ``python -m cuebench.sim.workbench.readme``.

The section between :data:`START` and :data:`END` in ``README.md`` (under "What it found") is
replaced by a table built from ``reports/run.json`` and each study's JSON
(``reports/studies/NN_name.json``): per study its verdict (the sentence the
study computed from its numbers) and its key numbers with their intervals
and scope (one session, or a population over sessions), under a line naming
the report's commit and date. Nothing in the section is typed by hand, so
it cannot drift from what the code measured; ``make readme`` rewrites it.

Bad input (no report, no markers, a broken JSON) is one line
``readme: error: ...`` and exit status 2; the README is written atomically.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.models.common.io import atomic_path
from cuebench.sim.workbench.studies import format_value

START = "<!-- results:start: written by `make readme` from reports/run.json; do not edit by hand -->"
END = "<!-- results:end -->"


def _load(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise CuebenchError(f"{path}: not found (run `make report` first)") from None
    except (ValueError, OSError) as exc:
        raise CuebenchError(f"{path}: unreadable JSON ({exc})") from None


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _numbers(record: dict, keys) -> str:
    heads = record.get("headlines", {})
    out = []
    for k in keys:
        e = heads.get(k)
        if e is None:
            continue
        scope = f" ({e['scope']})" if e.get("scope") else ""
        out.append(f"{_cell(e.get('description') or k)}: **{format_value(e)}**{scope}")
    return "<br>".join(out)


def results_block(report_dir) -> str:
    """The generated Results section (between the markers) for the report in ``report_dir``."""
    report_dir = Path(report_dir)
    run = _load(report_dir / "run.json")
    meta = run.get("meta", {})
    lines = [START, "",
             f"From the report of commit `{str(meta.get('git_commit', '?'))[:12]}`, generated "
             f"{meta.get('generated', '?')} on {meta.get('machine', {}).get('cpu', 'this machine')} "
             f"(the last report command took {meta.get('total_wall_s', '?')} s; a run with --only reruns some studies "
             "and keeps the others' last results). Each number says whether it comes from one teacher session "
             "or from a population of sessions; numbers without a scope come from the study's single session "
             "(see its page).", "",
             "| study | verdict (computed by the study) | key numbers |", "|---|---|---|"]
    for row in run.get("studies", []):
        study = row.get("study", "?")
        if row.get("status") != "ok":
            lines.append(f"| {study} | not available ({_cell(row.get('status', '?'))}) | |")
            continue
        record = _load(report_dir / "studies" / f"{study}.json")
        verdict = record.get("verdict") or {}
        keys = verdict.get("key_numbers") or sorted(record.get("headlines", {}))[:4]
        sentence = verdict.get("sentence", "no verdict recorded")
        lines.append(f"| {study} | {_cell(sentence)} | {_numbers(record, keys)} |")
    lines += ["", END]
    return "\n".join(lines)


def update_readme(readme, report_dir) -> bool:
    """Replace the README's results table (between the markers); True when the file changed."""
    readme = Path(readme)
    try:
        text = readme.read_text(encoding="utf-8")
    except OSError as exc:
        raise CuebenchError(f"{readme}: cannot read ({exc})") from None
    i, j = text.find(START), text.find(END)
    if i < 0 or j < i:
        raise CuebenchError(f"{readme}: no results markers ({START!r} ... {END!r})")
    new = text[:i] + results_block(report_dir) + text[j + len(END):]
    if new == text:
        return False
    with atomic_path(readme) as tmp:
        tmp.write_text(new, encoding="utf-8")
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cuebench.sim.workbench.readme", description=__doc__.splitlines()[0])
    parser.add_argument("--report", default="reports", help="report directory (default: reports)")
    parser.add_argument("--readme", default="README.md", help="README to update (default: README.md)")
    args = parser.parse_args(argv)
    try:
        changed = update_readme(args.readme, args.report)
    except CuebenchError as exc:
        print(f"readme: error: {exc}", file=sys.stderr)
        return 2
    print(f"readme: {'updated' if changed else 'unchanged'} {args.readme}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

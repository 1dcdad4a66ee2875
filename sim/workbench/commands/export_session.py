"""``cuebench export``: a demonstration set written as a session folder (CSV per demonstration, session.json, WAVs)."""
from __future__ import annotations

from pathlib import Path

from cuebench.sim.workbench.commands._limits import SET, add_limit_options, limits_from_args

NAME = "export"
HELP = "write a demonstration set (NetCDF) as a session folder (docs/session-folders.md)"


def configure(p) -> None:
    p.add_argument("demos", type=Path, metavar="SET.nc", help="demonstration set, e.g. from 'cuebench demos'")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="new or empty folder (written atomically)")
    add_limit_options(p, SET)


def run(args) -> int:
    from cuebench.models.common.data import load_demo_set
    from cuebench.sim.teacher.session_folder import write_session

    ds = load_demo_set(args.demos, limits=limits_from_args(args))
    write_session(ds, args.out)
    n_files = len(list(args.out.iterdir()))
    print(f"wrote {args.out}: {ds.sizes['demo']} demonstrations, {n_files} files")
    return 0

"""``cuebench import``: a session folder (CSV per demonstration, session.json, WAVs) into a demonstration set."""
from __future__ import annotations

import sys
from pathlib import Path

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench.commands._limits import add_limit_options, limits_from_args

NAME = "import"
HELP = "build a demonstration set (NetCDF) from a session folder of recorded demonstrations (docs/session-folders.md)"


def configure(p) -> None:
    p.add_argument("folder", type=Path, metavar="DIR", help="session folder holding session.json")
    p.add_argument("--out", type=Path, required=True, metavar="SET.nc", help="output set (written atomically)")
    p.add_argument("--steps", type=int, default=None,
                   help="time steps after rescaling (default: the folder's rescale entry, else 200)")
    p.add_argument("--duration", type=float, default=None,
                   help="rescaled duration T in s (default: the folder's rescale entry, else 8)")
    add_limit_options(p)


def run(args) -> int:
    from cuebench.models.common.data import save_demo_set
    from cuebench.sim.teacher.session_folder import read_session

    if args.out.suffix != ".nc":
        raise CuebenchError(f"--out: expected a .nc file name, got {args.out.name!r}")
    if args.out.is_dir():
        raise CuebenchError(f"--out: {args.out} is a directory")
    if args.steps is not None and args.steps < 2:
        raise CuebenchError(f"--steps: need at least 2, got {args.steps}")
    if args.duration is not None and not args.duration > 0:
        raise CuebenchError(f"--duration: must be positive, got {args.duration}")
    ds = read_session(args.folder, n_steps=args.steps, duration=args.duration, limits=limits_from_args(args),
                      progress=sys.stderr.isatty())
    save_demo_set(ds, args.out)
    n_audio = int((ds["audio_length"] > 0).sum()) if "audio_length" in ds else 0
    joints = ds.sizes.get("joint", 0)
    print(f"wrote {args.out}: {ds.sizes['demo']} demonstrations, objects {ds.attrs['objects']}, "
          f"{joints} joint(s), audio for {n_audio}; rescaled to {ds.sizes['time']} steps over "
          f"{float(ds.attrs['duration']):g} s")
    return 0

"""``cuebench cues``: annotate a demonstration set with the registered cues' traces (gaze, Eq. 1; speech, Eq. 2)."""
from __future__ import annotations

import math
import sys

from cuebench.models.common.errors import CuebenchError
from cuebench.sim.workbench.commands._limits import SET, add_limit_options, limits_from_args
from cuebench.sim.workbench.commands._teacher_options import add_cue_fault_argument, cue_fault_from_args

NAME = "cues"
HELP = ("add cue traces p_<cue> (gaze: Table II, Eq. 1; speech: Table III, Eq. 2; pointing: Table II on the "
        "pointing arm) to a demonstration set")


def configure(p):
    p.add_argument("demos", help="demonstration set (NetCDF) with head traces, e.g. from 'cuebench demos'")
    p.add_argument("--out", required=True, help="output NetCDF (written atomically)")
    p.add_argument("--half-angle", type=float, default=5.0, help="cone of vision half angle (degrees)")
    p.add_argument("--seed", type=int, default=0, help="seeds the narration and gaze noise")
    p.add_argument("--model", default=None, help="speech detector (NPZ); default: the trained default")
    add_cue_fault_argument(p, default=None)
    p.add_argument("--cues", default="gaze,speech",
                   help="comma-separated registered cues to compute (cuebench.sim.teacher.cue_sources.CUES)")
    p.add_argument("--no-speech", action="store_true", help="leave speech out of --cues")
    p.add_argument("--ignore-audio", action="store_true",
                   help="synthesize the narration even for demonstrations that carry recorded audio")
    add_limit_options(p, SET)


def run(args) -> int:
    from cuebench.models.common.data import load_demo_set, save_demo_set
    from cuebench.models.cues.prosody import SpeechDetector
    from cuebench.models.common.data import cue_variable
    from cuebench.sim.teacher.cue_sources import parse_cues
    from cuebench.sim.teacher.cues import annotate
    from cuebench.sim.teacher.detector import default_detector

    fault = cue_fault_from_args(args)
    if not (0 < args.half_angle < 90):
        raise CuebenchError(f"--half-angle: must lie in (0, 90) degrees, got {args.half_angle}")
    try:
        cues = tuple(n for n in parse_cues(args.cues) if not (args.no_speech and n == "speech"))
    except CuebenchError as exc:
        raise CuebenchError(f"--cues: {exc}") from None
    if not cues:
        raise CuebenchError("--cues: no cue left to compute (--no-speech removed the only one)")
    ds = load_demo_set(args.demos, limits=limits_from_args(args))
    det = None
    if "speech" in cues:
        det = SpeechDetector.load(args.model) if args.model else default_detector()
    out = annotate(ds, detector=det, seed=args.seed, half_angle=math.radians(args.half_angle),
                   cue_fault=fault, cues=cues,
                   use_audio=not args.ignore_audio, progress=sys.stderr.isatty())
    save_demo_set(out, args.out)
    what = " and ".join(cue_variable(n) for n in cues)
    heard = f" from the {out.attrs['speech_source']}" if cues[-1] == "speech" else ""
    print(f"wrote {args.out}: {out.sizes['demo']} demonstrations with {what}{heard}")
    return 0

"""``cuebench train-speech``: Table III's offline phase on a user's own recordings."""
from __future__ import annotations

from pathlib import Path

from cuebench.sim.workbench.commands._limits import AUDIO, add_limit_options, limits_from_args

NAME = "train-speech"
HELP = "train the attentional/neutral speech HMMs (Table III) from two folders of WAV utterances"


def configure(parser) -> None:
    parser.add_argument("attentional", type=Path, metavar="DIR_ATTENTIONAL",
                        help="folder of attentional utterances (*.wav), e.g. 'Look here!'")
    parser.add_argument("neutral", type=Path, metavar="DIR_NEUTRAL",
                        help="folder of neutral utterances (*.wav), e.g. read instructions")
    parser.add_argument("--out", type=Path, required=True, metavar="FILE",
                        help="detector file to write (.npz, plain arrays)")
    parser.add_argument("--method", choices=("ac", "shs", "shr"), default="ac",
                        help="pitch tracker: Praat autocorrelation (default), Praat SHS, or Sun's SHR")
    parser.add_argument("--seed", type=int, default=0, help="random_state of the HMM initialisation")
    add_limit_options(parser, AUDIO)


def run(args) -> int:
    from cuebench.models.common.errors import CuebenchError
    from cuebench.models.cues.prosody import train_detector

    if args.out.suffix.lower() != ".npz":
        raise CuebenchError(f"--out {args.out}: the detector file must end in .npz")
    det = train_detector(args.attentional, args.neutral, method=args.method, random_state=args.seed,
                         limits=limits_from_args(args))
    det.save(args.out)
    print(f"wrote {args.out} ({det.n_states}-state HMMs, pitch method {det.method}, W = {det.window} s)")
    return 0

"""The ``cuebench`` command line.

Errors in user input are one line on stderr (``cuebench: error: ...``) and
exit status 2, never a traceback; Ctrl-C is one line (``cuebench: interrupted``)
and exit status 130, for every subcommand.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from cuebench.models import __version__
from cuebench.models.common.errors import CuebenchError


def _command_modules():
    import cuebench.sim.workbench.commands as pkg
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"cuebench.sim.workbench.commands.{info.name}")


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors raised as :class:`CuebenchError`: one line, not usage text."""

    def error(self, message):
        raise CuebenchError(f"{message} (see '{self.prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    """The ``cuebench`` parser; building it and printing help import no heavy library.

    Each command module imports what its ``run`` needs inside ``run``
    (tests/test_cli_help.py checks it for every command's help).
    """
    parser = _Parser(
        prog="cuebench",
        description="Teach a simulated HOAP-3 arm from demonstrations and social cues (Calinon & Billard).")
    parser.add_argument("--version", action="version", version=f"cuebench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _command_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.configure(p)
        p.set_defaults(_run=mod.run)
    return parser


#: Exit status after Ctrl-C (SIGINT), as shells report a process ended by it (128 + 2).
EXIT_INTERRUPTED = 130


def main(argv=None) -> int:
    """Run one subcommand; errors and interrupts end in one line on stderr.

    Exit status 0 on success, 2 for bad input (:class:`CuebenchError`, unreadable files), 130
    after Ctrl-C. Every command writes its outputs atomically (:mod:`cuebench.models.common.io`), so
    an interrupt, or ``kill -9``, leaves each output and run-cache entry as it was or absent,
    never half-written; a rerun starts afresh.
    """
    try:
        return _dispatch(argv)
    except KeyboardInterrupt:
        print("cuebench: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _dispatch(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "_run", None):
            parser.print_help()
            return 0
        # after parsing, so that --help imports neither scipy (configure finds its OpenBLAS) nor threadpoolctl
        from cuebench.sim.workbench import pytensor_blas
        from threadpoolctl import threadpool_limits

        pytensor_blas.configure()   # before any command imports PyTensor: link it to scipy's OpenBLAS
        with threadpool_limits(limits=1):
            return int(args._run(args) or 0)
    except (CuebenchError, OSError, EOFError) as exc:
        print(f"cuebench: error: {_one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc) -> str:
    # messages quoting a library's error can span lines; the CLI promises one
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())

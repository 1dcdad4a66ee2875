"""One module per ``cuebench`` subcommand.

Each module defines ``NAME`` (the subcommand), ``HELP`` (one line),
``configure(parser)`` to add its arguments and ``run(args) -> int``.
:mod:`cuebench.sim.workbench.cli` discovers them, so adding a command touches no other file.
"""

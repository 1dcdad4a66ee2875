"""The workbench: the ``cuebench`` command line, derived-data builds, the report, studies, benchmarks, plots.

:mod:`.cli` and :mod:`.commands` (one module per subcommand),
:mod:`.build_data` (``make data``), :mod:`.report` (``make report``),
:mod:`.studies` (what notebooks record), :mod:`.bench` (``make bench``),
:mod:`.plots` and :mod:`.skillplots` (figures).
"""

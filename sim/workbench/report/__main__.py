"""``python -m cuebench.sim.workbench.report --out reports``: run every study, write the report."""
import sys

from cuebench.sim.workbench.report.scheduling import main

sys.exit(main())

"""The teaching loop: learn a skill, reproduce it in new situations, evaluate, teach incrementally.

:mod:`.reproduce` (learn, plan, execute), :mod:`.evaluate` (``cuebench
evaluate``: sessions x situations, joblib or Dask), :mod:`.teaching`
(learning curves, kinesthetic scaffolding), :mod:`.replay` (the teacher's own
motions on the robot), :mod:`.robustness` (paired perturbations of the cues),
:mod:`.bayes_priors` (the Bayesian cue models as covariance scales, and their
calibrations), :mod:`.run_cache` (results shared by one report's processes).
"""

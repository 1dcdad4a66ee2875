"""Bayesian cue models: what a cue says about where the hand goes, with its uncertainty.

:mod:`.bayes` (the envelope model, PyMC), :mod:`.bayes_niw` (normal-inverse-Wishart),
:mod:`.bayes_shape` (the shape model), :mod:`.cue_models` (the registry of models (a)-(d)),
:mod:`.calibration` and :mod:`.bayes_compare` (held-out comparison). Imports every other
sub-package except :mod:`cuebench.models.success_analysis`.
"""

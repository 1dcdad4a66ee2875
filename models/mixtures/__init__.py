"""Mixtures and regression: the skill learned from demonstrations (Sec. II, Table I).

:mod:`.em` and :mod:`.gmm` (GMM by EM), :mod:`.gmr` (regression), :mod:`.frames` (object frames),
:mod:`.incremental` (Sec. II-D), :mod:`.skill` (the generalization with cue priors), :mod:`.tpgmm`
and :mod:`.primitives` (TP-GMM, DMP and ProMP to compare with). Imports
:mod:`cuebench.models.common`, :mod:`~cuebench.models.kernels` and :mod:`~cuebench.models.cues`.
"""

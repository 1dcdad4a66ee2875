"""The success analysis of the experiments: which condition succeeds more often in a new session.

:mod:`.success` (hierarchical logistic regression on paired outcomes, the sign test; its compiled
log density is :mod:`cuebench.models.kernels.success_kernel`). Imports
:mod:`cuebench.models.common` and :mod:`cuebench.models.kernels` only.
"""

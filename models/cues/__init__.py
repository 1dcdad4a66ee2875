"""Social cues as saliency traces, and their fusion into priors.

:mod:`.gaze` (Table II, Eq. 1), :mod:`.prosody` with :mod:`.shr` (pitch) and :mod:`.gaussian_hmm`
(speech, Table III, Eq. 2), :mod:`.fusion` (Eq. 3). Imports :mod:`cuebench.models.common` and
:mod:`cuebench.models.kernels` only.
"""

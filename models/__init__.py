"""cuebench learning side: GMM/GMR (Table I), object frames, cues (Tables II-III,
Eqs. 1-3), incremental learning and Bayesian cue models.

Sub-packages by job. Imports point one way: each imports only sub-packages listed above it
(tests/test_packaging.py reads this list).

1. ``common``: errors, input checks and size limits, atomic files, demonstration sets, cores, library stacks
2. ``kernels``: numba-compiled kernels (EM, speech forward pass, nutpie log densities), smooth bases
3. ``cues``: gaze and speech saliency (Tables II-III, Eqs. 1-2), their fusion (Eq. 3)
4. ``mixtures``: GMM by EM, GMR, object frames, incremental learning, the skill, TP-GMM, DMP/ProMP
5. ``bayesian``: Bayesian cue models (a)-(d), their calibration and held-out comparison
6. ``success_analysis``: success rates per condition (imports common and kernels only)

``models`` never imports ``sim``: data flows teacher -> data -> models -> sim.
"""
__version__ = "0.1.0"

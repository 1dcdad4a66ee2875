"""cuebench learning side: GMM/GMR (Table I), object frames, cues (Tables II-III,
Eqs. 1-3), incremental learning and Bayesian cue models.

``models`` never imports ``sim``: data flows teacher -> data -> models -> sim.
"""
__version__ = "0.1.0"

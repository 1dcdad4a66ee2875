"""What every other sub-package of :mod:`cuebench.models` stands on (it imports none of them).

Bad input (:mod:`.errors`, :mod:`.checks`, :mod:`.limits`), files (:mod:`.io`'s atomic writers,
:mod:`.data`'s demonstration sets), and the machine and library stack the models run on
(:mod:`.compute`'s cores, :mod:`.compat`'s PyMC 5 / PyMC 6 differences).
"""

"""The names and limits of the teacher settings, without the teacher.

A leaf module (no NumPy, no physics) so that the command line can offer these
settings, e.g. as ``choices=`` of ``--teacher``, without importing
:mod:`cuebench.sim.teacher.demonstrator`, which uses them (its module docstring
says what each profile and setting means; :mod:`cuebench.sim.teacher.situation_design`
which situations each profile shows).
"""

#: The teacher profiles (Sec. III): broad coverage, near-copies, progressive moves, too different.
PROFILES = ("expert", "naive", "graded", "different")
#: The naive teacher's near-copies: standard deviation (m) of each object's x and y across a session.
NAIVE_SPREAD = 0.003
#: Largest ``spread`` accepted (m): beyond it the reachable annulus (about 4 cm deep) truncates the jitter.
MAX_SPREAD = 0.05
#: Cue faults of a session (:mod:`cuebench.sim.teacher.faults` says what each does).
CUE_FAULTS = ("none", "swap-gaze", "swap-speech", "shift", "gaze-off", "speech-off")
#: The teacher's narration voice (:mod:`cuebench.sim.teacher.real_voice`): espeak-ng, or a recorded speaker.
VOICES = ("espeak", "real")

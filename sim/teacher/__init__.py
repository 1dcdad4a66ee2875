"""The simulated teacher and what the robot perceives of it.

:mod:`.demonstrator` (``Teacher``: observational and kinesthetic
demonstrations, head pose, narration times, composed of :mod:`.situation_design` (which
situations, in which order), :mod:`.motion` (its own motion, joints and kinesthetic guidance)
and :mod:`.cue_behaviour` (its gaze and speech, and how reliable they are)), :mod:`.profiles` (the names
and limits of its settings, light enough for the command line), :mod:`.sensors` (orientation
sensors and encoders), :mod:`.voice` (the espeak-ng corpus and narration),
:mod:`.pitch_signals` (voiced signals of known f0), :mod:`.cue_sources` (the cue
room: one module per cue, gaze and speech, and their registry), :mod:`.cues` (the
registered cues' traces on a demonstration set), :mod:`.real_corpus` (recorded
speakers with neutral and PSOLA attentional twins, derived data),
:mod:`.speech_eval` (leave-one-speaker-out evaluation of the speech
detectors), :mod:`.detector` (the default and the real-voice speech
detectors, derived data), :mod:`.sessions` (seed streams and seeded teacher
sessions, new test situations).
"""

"""Teachers as a population: how consistent their motion is and how reliable their cues are.

Two kinds of teacher settings, used by :class:`cuebench.sim.teacher.demonstrator.Teacher`:

:class:`MotionStyle` -- how much a teacher's motion changes from one demonstration to the next
where the task leaves the hand free. ``CONSISTENT`` is the motion of every preset but
``different``; ``INCONSISTENT`` is the paper's "too different" teacher (Sec. III: untrained
users gave demonstrations "too similar or too different from one example to the other"):

=====================  ===========================  ===================================
setting                CONSISTENT                   INCONSISTENT
=====================  ===========================  ===================================
overall speed          exp(N(0, 0.12)) x nominal    exp(N(0, 0.35)) x nominal
each segment's time    exp(N(0, 0.08)) x            exp(N(0, 0.25)) x
approach side          pre-grasp xy N(0, 6 mm)      N(0, 25 mm)
approach height        U(3.5, 6) cm over the grasp  U(2.5, 9) cm
reach bulge            xy N(0, 1 cm), z U(0, 2) cm  xy N(0, 3 cm), z U(0, 5) cm
transport detour       sideways N(0, 1 cm)          N(0, 4 cm)
transport peak         U(5, 8) cm                   U(4, 11) cm
hesitation             never                        reach and transport each pause with
                                                    probability 0.5, U(0.3, 1.0) s, at
                                                    U(30, 70) % of the way
=====================  ===========================  ===================================

The grasp and release points keep their millimetric precision in both.

:class:`CueReliability` -- one session's cue quality:

* ``gaze``: with this probability the glance before each event (at the cylinder before the
  grasp, at the cube before the release) goes to the right object; otherwise to one of the two
  objects at random. 1 is Fig. 7's scripted gaze, 0 gaze no better than chance.
* ``gaze_timing``: standard deviation (s) of a shift of the gaze switch from the cylinder to the
  cube, nominally 0.1-0.3 s after the grasp (a negative shift looks at the cube before the grasp).
* ``gaze_duration``: each event glance is shortened by the factor ``exp(-|N(0, gaze_duration)|)``
  (its start comes later; the teacher looks over the table before it).
* ``stress``: with this probability the stressed word ("this", "there") is said at the event
  (nominally 0.15 +- 0.12 s before it); otherwise at a time unrelated to it (uniform over the
  demonstration), so the stress marks nothing. 0 is speech no better than chance.
* ``stress_timing``: standard deviation (s) of an extra shift of the time each word is said.

:class:`CuePopulation` -- the distribution a session's :class:`CueReliability` is drawn from
(probabilities from Beta distributions, jitters uniform). Defaults (:data:`CUE_POPULATIONS`):

========  ======================  ====================  ===================  ===================
profile   gaze, stress            gaze timing (s)       gaze duration        stress timing (s)
========  ======================  ====================  ===================  ===================
expert    Beta(19, 1), mean 0.95  U(0, 0.10)            U(0, 0.3)            U(0, 0.10)
naive     Beta(6, 2), mean 0.75   U(0.05, 0.30)         U(0.2, 0.8)          U(0.05, 0.30)
========  ======================  ====================  ===================  ===================

``graded`` draws from the expert population, ``different`` from the naive one. The cues' own
randomness has a stream of its own: the situations and the motion of a seed are the same
whatever the cue reliability (paired sessions). Why they differ:
in the paper the expert is a user who knows how the robot reads the cues and gives them on
purpose (looks at the object to be grasped, stresses the deictic words at the events), while an
untrained user looks around and speaks casually. The numbers are choices, not measurements;
the paper gives none.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
from cuebench.models.common.errors import CuebenchError

__all__ = ["MotionStyle", "CONSISTENT", "INCONSISTENT", "CueReliability", "CuePopulation", "CUE_POPULATIONS",
           "check_cue_reliability"]


def _range(name, v, lo=0.0):
    a, b = (float(x) for x in v)
    if not (np.isfinite(a) and np.isfinite(b) and lo <= a <= b):
        raise CuebenchError(f"{name}: need a range {lo} <= low <= high, got {v}")
    return a, b


@dataclass(frozen=True)
class MotionStyle:
    """Variability of a teacher's free motion between demonstrations (module docstring)."""

    speed_sd: float = 0.12
    segment_sd: float = 0.08
    approach_side: float = 0.006
    approach_height: tuple = (0.035, 0.06)
    reach_bulge: float = 0.01
    reach_lift: tuple = (0.0, 0.02)
    transport_bulge: float = 0.01
    transport_peak: tuple = (0.05, 0.08)
    hesitation: float = 0.0
    pause: tuple = (0.3, 1.0)

    def __post_init__(self):
        for f in ("speed_sd", "segment_sd", "approach_side", "reach_bulge", "transport_bulge"):
            v = getattr(self, f)
            if not (np.isfinite(v) and v >= 0):
                raise CuebenchError(f"{f}: must be a non-negative number, got {v}")
        for f in ("approach_height", "reach_lift", "transport_peak", "pause"):
            object.__setattr__(self, f, _range(f, getattr(self, f)))
        if not 0.0 <= self.hesitation <= 1.0:
            raise CuebenchError(f"hesitation: a probability in [0, 1], got {self.hesitation}")


CONSISTENT = MotionStyle()
INCONSISTENT = MotionStyle(speed_sd=0.35, segment_sd=0.25, approach_side=0.025, approach_height=(0.025, 0.09),
                           reach_bulge=0.03, reach_lift=(0.0, 0.05), transport_bulge=0.04,
                           transport_peak=(0.04, 0.11), hesitation=0.5, pause=(0.3, 1.0))


@dataclass(frozen=True)
class CueReliability:
    """One session's cue quality (module docstring). The defaults are Fig. 7's scripted cues."""

    gaze: float = 1.0
    gaze_timing: float = 0.0
    gaze_duration: float = 0.0
    stress: float = 1.0
    stress_timing: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                raise CuebenchError(f"cue reliability {f.name}: expected a number, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        for f in ("gaze", "stress"):
            if not 0.0 <= getattr(self, f) <= 1.0:
                raise CuebenchError(f"cue reliability {f}: a probability in [0, 1], got {getattr(self, f)}")
        for f in ("gaze_timing", "gaze_duration", "stress_timing"):
            if getattr(self, f) < 0:
                raise CuebenchError(f"cue reliability {f}: must be >= 0, got {getattr(self, f)}")

    @property
    def perfect(self) -> bool:
        return self == CueReliability()

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class CuePopulation:
    """Distribution of :class:`CueReliability` over sessions: Beta (a, b) probabilities, uniform (low, high) jitters."""

    gaze: tuple = (19.0, 1.0)
    gaze_timing: tuple = (0.0, 0.10)
    gaze_duration: tuple = (0.0, 0.3)
    stress: tuple = (19.0, 1.0)
    stress_timing: tuple = (0.0, 0.10)

    def __post_init__(self):
        for f in ("gaze", "stress"):
            a, b = (float(x) for x in getattr(self, f))
            if not (a > 0 and b > 0 and np.isfinite(a + b)):
                raise CuebenchError(f"cue population {f}: Beta parameters must be positive, got {getattr(self, f)}")
        for f in ("gaze_timing", "gaze_duration", "stress_timing"):
            object.__setattr__(self, f, _range(f"cue population {f}", getattr(self, f)))

    def draw(self, rng: np.random.Generator) -> CueReliability:
        """One session's reliability."""
        return CueReliability(gaze=rng.beta(*self.gaze), gaze_timing=rng.uniform(*self.gaze_timing),
                              gaze_duration=rng.uniform(*self.gaze_duration), stress=rng.beta(*self.stress),
                              stress_timing=rng.uniform(*self.stress_timing))


CUE_POPULATIONS = {
    "expert": CuePopulation(),
    "naive": CuePopulation(gaze=(6.0, 2.0), gaze_timing=(0.05, 0.30), gaze_duration=(0.2, 0.8), stress=(6.0, 2.0),
                           stress_timing=(0.05, 0.30)),
}
CUE_POPULATIONS["graded"] = CUE_POPULATIONS["expert"]
CUE_POPULATIONS["different"] = CUE_POPULATIONS["naive"]


def check_cue_reliability(value, name: str = "cue_reliability"):
    """``None`` (draw from the population), a :class:`CueReliability`, a dict of its fields, or a number
    ``r`` in [0, 1] (both probabilities ``r``, no timing or duration jitter)."""
    if value is None or isinstance(value, CueReliability):
        return value
    if isinstance(value, dict):
        unknown = set(value) - {f.name for f in fields(CueReliability)}
        if unknown:
            raise CuebenchError(f"{name}: unknown settings {sorted(unknown)}")
        return CueReliability(**value)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise CuebenchError(f"{name}: expected None, a number in [0, 1] or CueReliability, got {value!r}")
    r = float(value)
    if not (np.isfinite(r) and 0.0 <= r <= 1.0):
        raise CuebenchError(f"{name}: a probability in [0, 1], got {value}")
    return CueReliability(gaze=r, stress=r)

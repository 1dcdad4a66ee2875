"""The teacher's free hand: it points at the object it is about to reach, then at the one it drops on.

While the right hand demonstrates, the left (free) arm hangs at the teacher's side and is raised
twice: before the grasp it points at the cylinder, before the release at the cube, each time a
straight shoulder-to-fingertip ray aimed at the object's footprint on the table, held until just
after the event, then lowered (0.3 s minimum-jerk moves of the fingertip). The recorded traces are
``pointing_position`` (the left shoulder, moving with the measured torso) and ``pointing_direction``
(unit shoulder-to-fingertip ray), read by the pointing cue
(:mod:`cuebench.sim.teacher.cue_sources.pointing`) as the gaze cue reads the head.

Its quality, :class:`PointingReliability`, is drawn per session from :data:`POINTING_POPULATIONS`
(by profile), and all of its randomness (that draw, timing, aim, which object) comes from a stream
of the teacher's seed of its own: the gaze, the speech, the situations and the right hand's motion
are the same bit for bit with or without it, and do not depend on it (so pointing adds nothing by
construction of the other cues). The numbers are choices, not measurements; the paper has no
pointing.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.robot.kinematics import shoulder_position
from cuebench.sim.world.situations import TABLE_Z

#: The stream of a teacher seed the free hand draws from (``SeedSequence([seed, POINTING_STREAM])``).
POINTING_STREAM = 0xC0E7
#: The teacher's left shoulder (the right one mirrored) and free arm length, shoulder to fingertip (m).
LEFT_SHOULDER = shoulder_position() * np.array([1.0, -1.0, 1.0])
ARM_LENGTH = 0.30
#: Where the hanging arm's fingertip points: down, a little forward (unit).
REST_RAY = np.array([0.15, 0.0, -1.0]) / np.linalg.norm([0.15, 0.0, -1.0])
MOVE = 0.3   # s to raise or lower the arm


@dataclass(frozen=True)
class PointingReliability:
    """One session's pointing quality.

    ``right``: probability that each gesture points at the right object (else either object at
    random); ``timing``: standard deviation (s) of a shift of each gesture's start and end;
    ``aim``: standard deviation (rad) of the aim's angular error, per gesture, about each axis.
    """

    right: float = 1.0
    timing: float = 0.0
    aim: float = 0.0

    def __post_init__(self):
        for name, v in asdict(self).items():
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                raise CuebenchError(f"pointing reliability {name}: expected a number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not 0.0 <= self.right <= 1.0:
            raise CuebenchError(f"pointing reliability right: a probability in [0, 1], got {self.right}")
        if self.timing < 0 or self.aim < 0:
            raise CuebenchError(f"pointing reliability timing, aim: must be >= 0, got {self.timing}, {self.aim}")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class PointingPopulation:
    """Distribution of :class:`PointingReliability` over sessions: Beta ``right``, uniform timing and aim."""

    right: tuple = (19.0, 1.0)
    timing: tuple = (0.0, 0.10)
    aim: tuple = (0.0, float(np.radians(2.0)))

    def draw(self, rng: np.random.Generator) -> PointingReliability:
        """One session's pointing quality."""
        return PointingReliability(right=rng.beta(*self.right), timing=rng.uniform(*self.timing),
                                   aim=rng.uniform(*self.aim))


#: Per profile, as the gaze's and speech's populations: an expert points on purpose, a naive user casually.
POINTING_POPULATIONS = {
    "expert": PointingPopulation(),
    "naive": PointingPopulation(right=(6.0, 2.0), timing=(0.05, 0.30), aim=(float(np.radians(1.0)),
                                                                            float(np.radians(5.0)))),
}
POINTING_POPULATIONS["graded"] = POINTING_POPULATIONS["expert"]
POINTING_POPULATIONS["different"] = POINTING_POPULATIONS["naive"]


def _minjerk(s):
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s)


def _tilt(ray, sigma, rng):
    """``ray`` (3,) turned by N(0, sigma) rad about two axes perpendicular to it (unit)."""
    a = np.array([0.0, 0.0, 1.0]) if abs(ray[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(ray, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ray, e1)
    w = rng.normal(0.0, sigma, 2) if sigma > 0 else np.zeros(2)
    out = ray + np.tan(w[0]) * e1 + np.tan(w[1]) * e2
    return out / np.linalg.norm(out)


class FreeHand:
    """The teacher's pointing arm: its session quality and its own random stream.

    Parameters
    ----------
    profile : str
        A teacher profile (:data:`POINTING_POPULATIONS`).
    rng : numpy.random.Generator
        The free hand's own stream (:data:`POINTING_STREAM` of the teacher's seed).
    reliability : PointingReliability, optional
        Fixes the quality; default drawn from the profile's population with ``rng``.
    """

    def __init__(self, profile: str, rng: np.random.Generator, reliability: PointingReliability | None = None):
        if profile not in POINTING_POPULATIONS:
            raise CuebenchError(f"profile: expected one of {', '.join(POINTING_POPULATIONS)}, got {profile!r}")
        self.rng = rng
        self.reliability = reliability if reliability is not None else POINTING_POPULATIONS[profile].draw(rng)

    def gestures(self, t, events, situation) -> list:
        """The two gestures ``(start, end, aimed point (3,))``: cylinder before the grasp, cube before the release."""
        rel, rng = self.reliability, self.rng
        foot = {k: np.r_[p[:2], TABLE_Z] for k, p in (("cylinder", situation.cylinder), ("cube", situation.cube))}
        out, free_from = [], float(t[0])
        for event, right, other in (("grasp", "cylinder", "cube"), ("release", "cube", "cylinder")):
            name = right if rng.random() < rel.right else (right, other)[int(rng.integers(0, 2))]
            start = events[event] - rng.uniform(0.8, 1.2) + rng.normal(0.0, rel.timing)
            end = events[event] + rng.uniform(0.0, 0.1) + rng.normal(0.0, rel.timing)
            start = float(np.clip(start, free_from, t[-1] - 2 * MOVE))
            end = float(np.clip(end, start + MOVE, t[-1] - MOVE))
            ray = _tilt((foot[name] - LEFT_SHOULDER) / np.linalg.norm(foot[name] - LEFT_SHOULDER), rel.aim, rng)
            out.append((start, end, ray))
            free_from = end
        return out

    def fingertip(self, t, events, situation) -> np.ndarray:
        """The fingertip (n, 3) relative to the left shoulder at times ``t`` (s), robot frame (m).

        Keyframes of the ray (rest, a gesture's aim, rest, ...), each reached by a :data:`MOVE` s
        minimum-jerk move of the fingertip from where it was.
        """
        t = np.asarray(t, float)
        keys = [(float(t[0]), REST_RAY)]
        for start, end, ray in self.gestures(t, events, situation):
            keys += [(start, ray), (end, REST_RAY)]
        tip = np.empty((t.size, 3))
        tip[:] = ARM_LENGTH * REST_RAY
        for (t0, _), (t1, ray) in zip(keys[:-1], keys[1:]):
            a = (t >= t1)
            w = _minjerk((t[a] - t1) / MOVE)[:, None]
            tip[a] = tip[a] * (1 - w) + ARM_LENGTH * ray * w
        return tip


def pointing_traces(fingertip, torso=None) -> dict:
    """The recorded traces of the free arm: ``pointing_position`` (shoulder) and ``pointing_direction`` (unit ray).

    Parameters
    ----------
    fingertip : ndarray of shape (n, 3)
        :meth:`FreeHand.fingertip`, relative to the shoulder.
    torso : ndarray of shape (n, 3, 3), optional
        The measured torso orientation: the shoulder turns with it about the chest (the head's
        position is measured the same way); ``None`` for a still torso.
    """
    tip = np.asarray(fingertip, float)
    chest = np.r_[LEFT_SHOULDER[0], 0.0, LEFT_SHOULDER[2]]
    if torso is None:
        shoulder = np.broadcast_to(LEFT_SHOULDER, tip.shape).copy()
    else:
        shoulder = chest + np.einsum("nij,j->ni", torso, LEFT_SHOULDER - chest)
    return dict(pointing_position=shoulder, pointing_direction=tip / np.linalg.norm(tip, axis=1, keepdims=True))

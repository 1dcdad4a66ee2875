"""cuebench's world side, in rooms that import one way: workbench -> loop -> teacher/world -> robot -> models.

- :mod:`cuebench.sim.robot`: the arms behind one interface (:mod:`cuebench.sim.robot.arm`):
  the HOAP-3 right arm (URDF, forward kinematics and Jacobians, geometric and Jacobian IK,
  the servo rate limit) and the Franka Panda.
- :mod:`cuebench.sim.world`: situations of the stacking task (geometry, the
  reachable table, sampling) and the PyBullet world that plays them out.
- :mod:`cuebench.sim.teacher`: the simulated teacher (observational and
  kinesthetic demonstrations, sensors, voice and narration), what the robot
  perceives of it (cue annotation, the default speech detector) and seeded
  teacher sessions.
- :mod:`cuebench.sim.loop`: learning and reproduction, replay, evaluation,
  teaching curves and scaffolding, robustness, Bayesian priors for
  reproduction, the run cache.
- :mod:`cuebench.sim.workbench`: the command line, derived-data builds, the
  report, study recording, benchmarks and plots.

Two leaf modules serve every room: :mod:`cuebench.sim.paths` (where data and
reports live) and :mod:`cuebench.sim.derived` (derived data keyed by inputs).
"""

"""cuebench world side: HOAP-3 arm, kinematics and IK, the PyBullet stacking
world, the simulated teacher, and reproduction of learned skills."""

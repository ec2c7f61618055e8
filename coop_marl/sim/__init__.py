"""Simulation: robot specs, the float64 kinematics (and its compiled kernel), obstacle paths and
the PyBullet world (the only module that talks to PyBullet)."""

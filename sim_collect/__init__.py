"""The simulated bin: pybullet scene, suction cup and vacuum sensor, and the collector loop."""

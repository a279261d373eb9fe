"""trajwp: the Trajectory Waypoint paradigm for Vision-Language Navigation in Continuous Environments."""

__version__ = "0.1.0"

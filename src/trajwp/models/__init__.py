"""Models: encoders, the Trajectory Waypoint Predictor (TWP) and the node-centric CWP baseline."""

"""Training: the waypoint predictors (TWP and the CWP baseline)."""

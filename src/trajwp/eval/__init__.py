"""Evaluation: navigation metrics and the harness that runs agents through episodes."""

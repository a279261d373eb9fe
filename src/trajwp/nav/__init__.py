"""The agent loop: the interface every navigating agent fills, and the baseline agents."""

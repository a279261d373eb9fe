"""Navigation: the policies that drive the agent (the baselines and the navigator, each returning a typed
action), their maps, controllers and teacher, and the episode runner."""

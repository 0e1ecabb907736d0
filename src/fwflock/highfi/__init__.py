"""High-fidelity transfer test in JSBSim: a Skywalker X8 model, its autopilot, and the flight driver."""

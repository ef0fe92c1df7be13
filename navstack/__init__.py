"""navstack: the command line that ties the simulator, autopilot, policy and missions together."""

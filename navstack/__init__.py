"""navstack: the command line that ties the simulator, autopilot, policy and missions together
(:mod:`navstack.cli`), and the utilities every package shares: named random streams from
one seed (:mod:`navstack.seeding`) and the checks of the commands' settings
(:mod:`navstack.checks`)."""

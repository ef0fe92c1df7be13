"""Vehicle control, after PX4's controllers and with their parameter names.

* :mod:`autopilot.control.multirotor`: the multirotor cascade, position → velocity →
  thrust vector → attitude → body rates → torque, behind :class:`MultirotorController`.
* :mod:`autopilot.control.mixer`: quad-X allocation of torque and thrust to the motors.
* :mod:`autopilot.control.rover`: differential-drive speed, yaw-rate and heading control.

The controllers take plain state arrays (from the estimator, or the simulator's truth in
tests) and never import the simulator.
"""

"""Test support: machinery shared by tests, not part of the gameflight package.

- :mod:`support.lockstep`: the flyer's loop and the simulated PX4 vehicle in one
  process on one simulated clock, over real UDP sockets on loopback.
"""

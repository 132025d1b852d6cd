"""Test support shared by the tests and the benchmark scripts; not part of the gameflight package.

- :mod:`support.fuzz`: the wire fuzzer (MAVLink frames and pose packets);
- :mod:`support.campaign`: the fault campaign (real vehicle, relay, fly and fuzz processes);
- :mod:`support.campaign_files`: small Monte Carlo campaign and mission files (``gameflight campaign`` tests);
- :mod:`support.lockstep`: the flyer's loop and the simulated vehicle in one process on one
  simulated clock, over real UDP sockets on loopback.

Imported as ``support`` with tests/ on ``sys.path`` (pytest puts it there for tests/conftest.py;
the benchmarks insert it).
"""

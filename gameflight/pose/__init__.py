"""Pose sources for ``fly``: the autopilot's telemetry, a UDP pose stream, motion capture."""

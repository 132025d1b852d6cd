"""Typed configuration: every pydantic model of gameflight (mission, vehicle, sitl, fly, plant, disturbance).

Depends only on :mod:`gameflight.core`, :mod:`gameflight.errors` and the pose
sources that a ``fly.pose`` entry builds. Nothing here prints or touches a socket.
"""

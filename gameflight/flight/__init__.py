"""The ``fly`` session: pose sources, the real-time loop, failsafes, logs."""

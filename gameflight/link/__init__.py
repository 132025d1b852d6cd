"""MAVLink: the pymavlink adapter, PX4 conventions, and the simulated vehicle on the wire."""

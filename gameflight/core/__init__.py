"""The mathematics of gameflight: pure numpy/scipy, no I/O, no CLI, no MAVLink.

Frames here are the paper's: world z up (gravity along -z_W), body z along
the thrust. Quaternions are scalar first, q = [w, x, y, z], body to world.
"""

"""The model layer: poses, modes, closed-form modified Dubins paths, guards, simulation.

Pure NumPy: no I/O, no plotting.  Lengths are normalised by R_min unless a function
says otherwise; time is in seconds; angles in radians, world frame (y up, θ CCW).
"""

__version__ = "0.1.0"

"""A planar quadrotor (6 states, nonlinear) reduced to a point mass."""

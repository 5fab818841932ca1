"""A road vehicle: a kinematic bicycle, a point mass and a single integrator, all as ODEs."""

"""A building's thermal zone: a 3R3C model (air, wall, slab) and a lumped 1R1C model, both as ODEs."""

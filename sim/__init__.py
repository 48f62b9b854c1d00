"""armreflex.sim."""

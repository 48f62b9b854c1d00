"""armreflex.training."""

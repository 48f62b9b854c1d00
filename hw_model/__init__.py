"""armreflex.hw_model."""

"""armreflex.sw."""

"""armreflex.rtl."""

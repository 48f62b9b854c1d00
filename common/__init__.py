"""Helpers every layer may import: file writes and project locations (standard library only)."""

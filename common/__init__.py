"""Helpers every layer may import: file writes, project locations, and the Ray helper.

Standard library only at import time (Ray is imported inside the calls that use it).
"""

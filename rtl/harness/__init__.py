"""Simulation harness: cocotb runner, testbenches, stream driver and test vectors."""

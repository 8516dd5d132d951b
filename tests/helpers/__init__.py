"""Helpers shared by the test modules, by subject (no test module imports another)."""

"""Helpers shared by the graph tests."""

"""Synthetic missions and the J1939 log writer (ground truth for tests and the demo)."""

"""Benchmarks (``teleop bench ...``): each runs the real processes and prints a table or JSON."""

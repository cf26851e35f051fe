"""The ``teleop`` command line: launcher, router, benchmarks and tools."""

"""Viewer service: everything on the bus, logged to rerun (spawned viewer, .rrd file or gRPC/web)."""

"""Ingest service: input devices (the virtual operator, recordings) onto the bus."""

"""Smoothers that turn 50 Hz arm increments into a 1 kHz target pose
(see services.sync.smoother)."""

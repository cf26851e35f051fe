"""Kinematics service: both bands' IMU samples -> arm pose increments (paper eq. 1-4)."""

"""``teleop emg``: the grasp detector's tools (train, evaluate, bench, calibrate),
its scoring and plots."""

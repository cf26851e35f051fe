"""The paper's three tasks (free motion, handover, pick and place): geometry and success detectors.

``layout``: where things are, per trial seed (pure, no MuJoCo); ``detectors.make_monitor``: the
success detector of a compiled scene (protocol in ``monitor``, criteria in each task's module);
``report``: the robot node's TaskState publishing.
"""

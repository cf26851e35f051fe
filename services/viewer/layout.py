"""The rerun blueprint the viewer opens with, and the entity paths it logs to."""

from __future__ import annotations

import rerun.blueprint as rrb

WORLD = "world"  # robot base frame Σ_MB (Σ_S is aligned with it by P1)
ROBOT_TCP_TRAIL = f"{WORLD}/robot/tcp_trail"
ROBOT_TCP = f"{WORLD}/robot/tcp"
ROBOT_JOINTS = f"{WORLD}/robot/joint_transforms"
OPERATOR_WRIST_TRAIL = f"{WORLD}/operator/wrist_trail"
TASK_SCENE = f"{WORLD}/task/scene"  # table, obstacles, markers (robot --scene)
TASK_OBJECT = f"{WORLD}/task/cube"
TASK_LOG = "task"
EMG = "emg"
GRIP = "grip"
LATENCY = "latency_ms"
STATUS = "robot_status"
HEALTH = "health"  # faults the services count, robot fault statuses (text log)
TIMELINE = "time"


def blueprint() -> rrb.Blueprint:
    """3D view of both trails and the robot; EMG, grip, latency and status over time;
    task and health logs."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=f"/{WORLD}", name="robot base frame"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"/{EMG}", name="sEMG (counts)"),
                rrb.TimeSeriesView(origin=f"/{GRIP}", name="grip probability / closed"),
                rrb.TimeSeriesView(origin=f"/{LATENCY}", name="latency per hop (ms)"),
                rrb.TimeSeriesView(origin=f"/{STATUS}", name="robot status code"),
                rrb.TextLogView(origin=f"/{TASK_LOG}", name="task"),
                rrb.TextLogView(origin=f"/{HEALTH}", name="health: faults, robot halts"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )

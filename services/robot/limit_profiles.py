"""The Panda's motion limits: the datasheet's (the ceiling for a real arm), a conservative profile
below it, and the simulation's defaults.

``datasheet``: Franka Emika Panda datasheet / libfranka's documented limits: Cartesian translation
1.7 m/s and 13 m/s², rotation 2.5 rad/s and 25 rad/s²; joint velocities 2.175 (joints 1-4) and
2.61 rad/s (5-7), joint accelerations 15, 7.5, 10, 12.5, 15, 20, 20 rad/s². A real arm must not be
commanded beyond them (its reflexes stop it there); the robot service warns when a profile is.

``sim`` (the RobotParams defaults): 1 m/s and 5 m/s², 3 rad/s and 15 rad/s², joint accelerations 4×
the datasheet's, which the simulated drives follow. Above the datasheet on the joints' accelerations
and the rotation speed: for the simulated Panda only. It stays the default because the datasheet's
joint accelerations (a quarter) fail the simulated arm's own behaviour tests (re-engaging, braking
to a hold, the workspace edge, tests/unit/test_robot_sim.py) and cost the shapes 0.2-1.1 mm
(docs/ik.md).

``conservative``: about 60 % of the datasheet's speeds and 40 % of its accelerations, for a first
run on a real arm, a cluttered cell or a new operator: the TCP still follows everyday motions
(~0.5 m/s) but lags fast ones, reported as SPEED_LIMITED.

Chosen with ``--limits`` (robot service, ``teleop up``, the benches); fields given in ``--params``
win over the profile.
"""

from __future__ import annotations

DATASHEET: dict[str, object] = {
    "ee_speed_limit_m_s": 1.7,
    "ee_accel_limit_m_s2": 13.0,
    "ee_angular_speed_limit_rad_s": 2.5,
    "ee_angular_accel_limit_rad_s2": 25.0,
    "joint_velocity_limits_rad_s": (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
    "joint_accel_limits_rad_s2": (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
}

CONSERVATIVE: dict[str, object] = {
    "ee_speed_limit_m_s": 1.0,
    "ee_accel_limit_m_s2": 5.0,
    "ee_angular_speed_limit_rad_s": 1.5,
    "ee_angular_accel_limit_rad_s2": 10.0,
    "joint_velocity_limits_rad_s": (1.3, 1.3, 1.3, 1.3, 1.6, 1.6, 1.6),
    "joint_accel_limits_rad_s2": (6.0, 3.0, 4.0, 5.0, 6.0, 8.0, 8.0),
}

PROFILES = {"sim": {}, "datasheet": DATASHEET, "conservative": CONSERVATIVE}


def over_ceiling(values: dict[str, object]) -> list[str]:
    """Fields of ``values`` above the datasheet's (per joint for the tuples), as messages."""
    problems = []
    for name, ceiling in DATASHEET.items():
        value = values[name]
        if isinstance(ceiling, tuple):
            over = [
                f"joint {j + 1}: {v:g} > {c:g}"
                for j, (v, c) in enumerate(zip(value, ceiling))
                if v > c
            ]
            problems += [f"{name} {o}" for o in over]
        elif value > ceiling:
            problems.append(f"{name} {value:g} > {ceiling:g}")
    return problems

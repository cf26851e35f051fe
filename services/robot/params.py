"""Every tunable of the robot bridge, with units, in one validated parameter set.

Frames: positions and the workspace box are in the robot base frame Σ_MB (``panda_link0``),
metres. Defaults follow the Panda's datasheet and MoveIt Servo where one exists. Override any
subset from a JSON or YAML file: ``python -m services.robot --params my_params.yaml``.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from common import panda
from common.params import Params
from services.robot.limit_profiles import DATASHEET, PROFILES, over_ceiling

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Joint7 = tuple[Positive, Positive, Positive, Positive, Positive, Positive, Positive]
Point3 = tuple[float, float, float]

#: Control period [s]: one governor + IK + PD + physics step per MuJoCo step.
CONTROL_PERIOD_S = panda.TIMESTEP_S


class RobotParams(Params):
    """Parameters of the robot bridge (units in each name)."""

    # -- IK (services/robot/ik/) ------------------------------------------------------------
    ik_solver: Literal["dls", "qp"] = Field(
        "dls",
        description="the IK step: 'dls' (the compiled damped least squares step, "
        "services/robot/ik/dls.py, the reference) or 'qp' (services/robot/ik/qp.py: "
        "joint limits as constraints, position first, orientation below it, posture "
        "in the null space). Not yet the default: its step does not tell the "
        "governor when the joint limits held the TCP back (see docs/ik.md)",
    )
    qp_orientation_weight: NonNegative = Field(
        0.1, description="QP: weight of the orientation task against the position's 1 [m²/rad²]"
    )
    qp_posture_weight: NonNegative = Field(
        1e-4, description="QP: weight of the posture task (soft null space) [m²/rad²]"
    )
    ik_damping: Positive = Field(0.05, description="DLS damping λ (regularises J Jᵀ + λ² I)")
    ik_gain_per_s: Annotated[float, Field(gt=0, le=1000)] = Field(
        100.0, description="rate at which the IK corrects the TCP pose error [1/s] (at most 1/dt)"
    )
    posture_gain_per_s: NonNegative = Field(
        1.0, description="null-space pull towards the home posture [1/s]"
    )
    joint_step_cap_rad: Positive = Field(
        0.002, description="largest change of any joint command per tick [rad] (2 rad/s at 1 kHz)"
    )
    joint_velocity_limits_rad_s: Joint7 = Field(
        DATASHEET["joint_velocity_limits_rad_s"],
        description="joint velocity limits [rad/s] (the datasheet's); "
        "per tick cap = min(this·dt, joint_step_cap_rad)",
    )
    joint_accel_limits_rad_s2: Joint7 = Field(
        (60.0, 30.0, 40.0, 50.0, 60.0, 80.0, 80.0),
        description="joint command acceleration limits [rad/s²], also the braking before position "
        "limits; 4x the Panda datasheet's trajectory-generator limits, which the simulated drives "
        "(87 / 12 Nm) still follow, so the TCP keeps up with ee_accel_limit_m_s2. Above the "
        "datasheet: a real arm takes --limits datasheet (services/robot/limit_profiles.py)",
    )
    joint_limit_margin_rad: NonNegative = Field(
        0.1, description="commands stay this far inside the joint position limits [rad]"
    )
    singularity_slowdown_cond: Positive = Field(
        17.0, description="Jacobian condition number above which motion towards a singularity slows"
    )
    singularity_halt_cond: Positive = Field(
        30.0, description="condition number above which motion towards a singularity stops"
    )

    # -- orientation mapping (services/robot/orientation_mapping.py) ------------------------
    orientation_mode: Literal["full", "yaw", "none"] = Field(
        "full",
        description="how the operator's forearm rotation since engaging turns the TCP: "
        "'full' (the paper's eq. 16-17), 'yaw' (heading only: the rotation's twist about the "
        "base z axis), 'none' (position only: the TCP keeps the orientation it engaged with)",
    )
    orientation_scale: Annotated[float, Field(ge=0, le=2, allow_inf_nan=False)] = Field(
        1.0, description="scale of the mapped rotation angle (its rotation vector times this)"
    )

    # -- target governor (services/robot/safety.py) ---------------------------------------
    workspace_min_m: Point3 = Field(
        (0.15, -0.55, 0.03), description="workspace box lower corner [m, Σ_MB]"
    )
    workspace_max_m: Point3 = Field(
        (0.75, 0.55, 0.85), description="workspace box upper corner [m, Σ_MB]"
    )
    max_target_distance_m: Positive = Field(
        3.0, description="targets farther than this from the base are invalid, not clipped [m]"
    )
    ee_speed_limit_m_s: Positive = Field(1.0, description="TCP linear speed limit [m/s]")
    ee_accel_limit_m_s2: Positive = Field(5.0, description="TCP linear acceleration limit [m/s²]")
    ee_angular_speed_limit_rad_s: Positive = Field(
        3.0,
        description="TCP angular speed limit [rad/s] (above "
        "the datasheet's 2.5: see joint_accel_limits_rad_s2)",
    )
    ee_angular_accel_limit_rad_s2: Positive = Field(
        15.0, description="TCP angular acceleration [rad/s²]"
    )
    goal_velocity_feedforward: bool = Field(
        False,
        description="the governor feeds the targets' own velocity forward "
        "(services/robot/goal_velocity.py): a moving target is followed "
        "without the braking profile's lag v²/(2·ee_accel_limit_m_s2)",
    )
    goal_velocity_time_constant_s: NonNegative = Field(
        0.01, description="low-pass time constant of that velocity estimate [s] (0: none)"
    )
    stale_timeout_s: Positive = Field(0.1, description="no new target for this long: stop [s]")
    target_max_age_s: Positive = Field(
        0.1,
        description="a target published (publish_ts_ns) longer ago "
        "than this when it arrives is dropped as stale [s]: held up on "
        "the way or replayed; no fresher than the watchdog is useful",
    )
    target_max_source_age_s: Positive = Field(
        2.0,
        description="an engaged target whose sensor sample (source_ts_ns) is older than "
        "this when it arrives is dropped [s]: the chain from the bands has stalled. "
        "Generous: it allows for Bluetooth delivery, network delay, sync holding the "
        "target through a lost burst of increments (0.3 s) and a virtual operator on a "
        "loaded host delivering its samples a second or more behind its script",
    )
    stop_decel_m_s2: Positive = Field(
        5.0, description="linear deceleration of a smooth stop [m/s²]"
    )
    stop_angular_decel_rad_s2: Positive = Field(
        15.0, description="angular deceleration of a stop [rad/s²]"
    )
    lag_tolerance_m: Positive = Field(
        0.02,
        description="commanded TCP this far behind the target: status SPEED_LIMITED [m] "
        "(following at speed v lags by about v²/(2·ee_accel_limit_m_s2): 9 mm at 0.3 m/s)",
    )
    lag_tolerance_rad: Positive = Field(0.1, description="same for orientation [rad]")

    # -- joint controller and gripper (services/robot/controller.py, sim.py) ----------------
    pd_kp_nm_per_rad: Joint7 = Field(
        (600, 600, 600, 600, 250, 150, 50), description="joint stiffness [Nm/rad]"
    )
    pd_kd_nms_per_rad: Joint7 = Field(
        (50, 50, 50, 50, 20, 20, 10), description="joint damping [Nm s/rad]"
    )
    gripper_force_limit_n: Positive = Field(
        panda.GRIPPER_FORCE_LIMIT_N, description="largest grasp force of the gripper [N]"
    )
    gripper_speed_m_s: Positive = Field(
        0.1,
        description="rate of the commanded finger width "
        "[m/s] (Franka Hand: about 0.05 m/s per finger)",
    )
    gripper_closed_width_m: NonNegative = Field(
        0.0, description="finger width commanded when closed [m]"
    )
    gripper_open_width_m: Positive = Field(
        panda.GRIPPER_MAX_WIDTH_M, description="width when open [m]"
    )

    # -- franka backend (services/robot/backends/franka.py) -----------------------------------
    franka_stiffness_nm_per_rad: Joint7 = Field(
        (300, 300, 300, 300, 125, 75, 25),
        description="joint impedance stiffness of the franka backend [Nm/rad] "
        "(half the MuJoCo PD's: those made franky-sim's FR3 oscillate, see franka.py)",
    )
    franka_damping_nms_per_rad: Joint7 = Field(
        (35, 35, 35, 35, 14, 14, 7),
        description="joint impedance damping of the franka backend [Nm s/rad]",
    )
    franka_acceleration_feedforward: bool = Field(
        False,
        description="add M(q)·q̈ of the IK's command to the franka backend's "
        "torques (smooth commands only: the torque-rate limit distorts a noisy one)",
    )
    franka_max_torque_step_nm: Positive = Field(
        1.0,
        description="largest change of a commanded joint "
        "torque per 1 ms cycle [Nm] (franky's max_delta_tau)",
    )
    franka_start_dynamics_factor: Annotated[float, Field(gt=0, le=1)] = Field(
        0.1,
        description="share of the arm's velocity, acceleration and jerk limits of the move "
        "to the start pose, before teleoperation (only when a start pose is asked for)",
    )

    # -- start pose ---------------------------------------------------------------------------
    start_tcp_position_m: Point3 | None = Field(
        None,
        description="start with the TCP here [m, Σ_MB], pointing down as at "
        "the ready pose (common.panda.HOME_Q), solved by IK from it; also the "
        "posture the IK keeps. None: the ready pose (TCP at 0.307, 0, 0.487). "
        "Places the operator's workspace in the arm's dexterous region: with "
        "the TCP pointing down, the Panda nears a singularity above z ~0.7 m",
    )

    # -- node ---------------------------------------------------------------------------------
    state_publish_hz: Positive = Field(100.0, description="RobotState publish rate [Hz]")
    control_phase_s: Annotated[float, Field(ge=0, lt=CONTROL_PERIOD_S)] | None = Field(
        0.0008,
        description="when in each period of the host's monotonic clock the control tick "
        "runs [s]. The sync's control loop ticks at phase 0 (services/sync/node.py), so "
        "its target is here by the robot's next tick: its tick and the hop through the "
        "router took 0.2-0.7 ms on a 2-core VM (at 0.65 ms over 1 % of the targets came a "
        "tick late). The hop then costs the same every run, not 0-1 ms more depending on "
        "when the two processes started. Sync on another host: the clocks are unrelated "
        "and the offset arbitrary. None: the loop keeps the phase it started with",
    )

    @model_validator(mode="after")
    def _consistent(self) -> RobotParams:
        if self.singularity_halt_cond <= self.singularity_slowdown_cond:
            raise ValueError("singularity_halt_cond must exceed singularity_slowdown_cond")
        if any(lo >= hi for lo, hi in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ValueError("workspace_min_m must be below workspace_max_m on every axis")
        if not self.gripper_closed_width_m < self.gripper_open_width_m <= panda.GRIPPER_MAX_WIDTH_M:
            raise ValueError(
                f"need gripper_closed_width_m < gripper_open_width_m <= {panda.GRIPPER_MAX_WIDTH_M}"
            )
        return self

    @property
    def joint_step_caps_rad(self) -> np.ndarray:
        """Per-joint largest change per tick [rad]."""
        per_tick = np.array(self.joint_velocity_limits_rad_s) * CONTROL_PERIOD_S
        return np.minimum(per_tick, self.joint_step_cap_rad)

    @classmethod
    def with_limits(cls, limits: str = "sim", **fields) -> RobotParams:
        """Defaults with a limits profile (``sim``: the defaults,
        ``datasheet`` or ``conservative``), then ``fields``."""
        if limits not in PROFILES:
            raise ValueError(
                f"unknown limits profile {limits!r}: choose one of {', '.join(PROFILES)}"
            )
        return cls.model_validate({**PROFILES[limits], **fields})

    @property
    def above_datasheet(self) -> list[str]:
        """The limits above the Panda's datasheet
        (empty for ``--limits datasheet`` or ``conservative``)."""
        return over_ceiling(self.model_dump())

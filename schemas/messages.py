"""Typed messages exchanged between services.

Conventions (the same everywhere in the code base):
- Quaternions are (w, x, y, z), unit norm, Hamilton product.
- Positions are metres; the shoulder frame Σ_S is aligned with the robot base frame Σ_MB
  (the paper's precondition P1), so both use the same axes: x forward, y left, z up.
- Timestamps are integer nanoseconds of the Unix epoch clock (``time.time_ns()``), which every
  process on a host shares; ``source_ts_ns`` is the time of the sensor sample a message derives
  from, ``publish_ts_ns`` is stamped by the bus when the message is sent.

Every model rejects NaN/inf, wrong shapes, unknown fields and unknown schema versions, so a bad
payload fails validation at the receiving bus and is counted and dropped there.
"""

from __future__ import annotations

import math
from enum import Enum, IntEnum
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

SCHEMA_VERSION = 1

#: Accepted deviation of a quaternion's norm from 1 before it is rejected (sensor quaternions are
#: quantised, e.g. Myo int16 / 16384); accepted quaternions are renormalised.
QUATERNION_NORM_TOLERANCE = 0.02

Finite = Annotated[float, Field(allow_inf_nan=False)]
#: Non-negative int that fits int64 (sequence numbers, nanosecond timestamps).
UInt63 = Annotated[int, Field(ge=0, le=2**63 - 1)]


def _unit_quaternion(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(
            f"quaternion norm {norm:.4f} is not 1 (tolerance {QUATERNION_NORM_TOLERANCE})"
        )
    return tuple(c / norm for c in q)  # type: ignore[return-value]


#: Unit quaternion (w, x, y, z).
Quaternion = Annotated[tuple[Finite, Finite, Finite, Finite], AfterValidator(_unit_quaternion)]
#: 3-vector, metres unless the field name says otherwise.
Vector3 = tuple[Finite, Finite, Finite]
#: One EMG sample: 8 channels of raw Myo counts (signed bytes).
EmgSample = Annotated[
    list[Annotated[int, Field(ge=-128, le=127)]], Field(min_length=8, max_length=8)
]


class Message(BaseModel):
    """Header shared by every message."""

    model_config = ConfigDict(extra="forbid")

    schema_version: Literal[1] = SCHEMA_VERSION
    session: str = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$", description="teleoperation session id")
    seq: UInt63 = Field(description="per-publisher sequence number, +1 per message")
    source_ts_ns: UInt63 = Field(description="time of the sensor sample this derives from [ns]")
    publish_ts_ns: UInt63 = Field(default=0, description="send time, stamped by the bus [ns]")


class Band(str, Enum):
    """Which armband a sample comes from."""

    UPPER = "upper"
    FOREARM = "forearm"


class ImuSample(Message):
    """Orientation of one armband w.r.t. its own inertial frame Σ_I (not yet yaw-aligned), 50 Hz."""

    band: Band
    quaternion: Quaternion
    gyro_dps: Vector3 | None = Field(default=None, description="angular rate [deg/s], band frame")
    accel_g: Vector3 | None = Field(default=None, description="specific force [g], band frame")


class EmgFrame(Message):
    """Raw 8-channel sEMG of the forearm band: 1..64 consecutive samples at ``sample_rate_hz``.

    ``source_ts_ns`` is the time of the *last* sample in ``samples``.
    """

    samples: Annotated[list[EmgSample], Field(min_length=1, max_length=64)]
    sample_rate_hz: Annotated[float, Field(gt=0, le=10_000)] = 200.0


class GripState(Message):
    """Grasp recognition output (paper eq. 9-11): P(contraction) and the gripper decision."""

    probability: Annotated[float, Field(ge=0.0, le=1.0)]
    closed: bool


class ArmIncrement(Message):
    """Arm pose increment (paper eq. 3-4), with the absolute pose it came from (eq. 2).

    All in the shoulder frame Σ_S, after the initial pose correction (P1). The absolute pose
    lets a consumer recover from a lost increment instead of keeping a permanent offset.
    """

    delta_p_m: Vector3 = Field(description="Δp_SW(t) = p_SW(t) - p_SW(t-1) [m]")
    delta_q: Quaternion = Field(description="ΔQ_F(t) = Q_F(t) ⊗ Q_F(t-1)^-1")
    wrist_position_m: Vector3 = Field(description="p_SW(t), shoulder to wrist [m]")
    forearm_quaternion: Quaternion = Field(description="Q_F(t), forearm orientation in Σ_S")
    prev_seq: int = Field(
        ge=-1, le=2**63 - 1, description="seq of the increment this one is relative to; -1 first"
    )


class RobotTarget(Message):
    """End-effector target in the robot base frame Σ_MB, published by sync at 1 kHz."""

    position_m: Vector3
    quaternion: Quaternion
    gripper_closed: bool
    engaged: bool = Field(description="operator clutch: False = the robot must hold")


class RobotStatus(IntEnum):
    """Why the robot is (not) following, most severe wins. Mirrors MoveIt Servo's status codes."""

    OK = 0
    NOT_ENGAGED = 1  # start-up guard or clutch open: holding
    SPEED_LIMITED = 2  # target step clipped to the speed/acceleration limit
    WORKSPACE_LIMIT = 3  # target clipped to the workspace box
    SINGULARITY_SLOWDOWN = 4  # condition number above the slow-down threshold
    JOINT_LIMIT = 5  # a joint is within the margin of its limit
    SINGULARITY_HALT = 6  # condition number above the halt threshold: motion towards it stopped
    STALE_TARGET = 7  # no target within the watchdog period: decelerated to a hold
    INVALID_TARGET = 8  # target rejected (non-finite, unreachable)
    ESTOP = 9  # emergency stop latched; needs a reset command
    ROBOT_FAULT = (
        10  # the arm stopped itself (a libfranka reflex or error); a reset command recovers it
    )


class RobotState(Message):
    """Measured robot state (MuJoCo or a real arm), >= 100 Hz.

    ``source_ts_ns`` is the source timestamp of the newest target in use (for end-to-end latency);
    ``measured_ts_ns`` is when the joint state was sampled.
    """

    measured_ts_ns: UInt63
    source_applied_ts_ns: UInt63 = Field(
        default=0,
        description="when the robot loop first commanded a target with this source_ts_ns [ns]",
    )
    joint_positions_rad: Annotated[list[Finite], Field(min_length=1, max_length=16)]
    ee_position_m: Vector3
    ee_quaternion: Quaternion
    gripper_width_m: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
    status: RobotStatus
    engaged: bool


class CommandKind(str, Enum):
    ENGAGE = "engage"  # close the clutch: motion resumes from where the robot is
    DISENGAGE = "disengage"  # open the clutch: the robot holds, the operator moves freely
    ESTOP = "estop"  # latch an emergency stop
    RESET = "reset"  # clear a latched e-stop (the robot stays disengaged)
    CALIBRATE = "calibrate"  # operator is in the reference pose: re-estimate band offsets
    REZERO = "rezero"  # remove accumulated yaw drift without moving the robot
    # open the gripper now (it holds when grasp decisions stop); the next decision rules
    RELEASE = "release"


class Command(Message):
    """Operator or supervisor command, on one key for the whole session."""

    kind: CommandKind
    issuer: str = Field(default="operator", max_length=64)


class OperatorTruth(Message):
    """Ground truth of the virtual operator (simulation only): true wrist pose and grip intent."""

    wrist_position_m: Vector3
    forearm_quaternion: Quaternion
    grip_intent: bool


class TaskOutcome(str, Enum):
    WAITING = "waiting"  # the scene is set, the operator has not engaged yet
    RUNNING = "running"  # the clock runs from the first engage
    SUCCESS = "success"
    FAILURE = "failure"


class TaskState(Message):
    """Progress of the task the robot's scene poses (``robot --scene``), at 10 Hz and on change.

    Times are simulation seconds from the first engage; ``source_ts_ns`` is when it was judged.
    """

    task: str = Field(max_length=64)
    scene_seed: int = Field(ge=0, le=2**63 - 1)
    outcome: TaskOutcome
    steps_done: int = Field(ge=0, le=1000)
    steps_total: int = Field(ge=0, le=1000)
    elapsed_s: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
    completion_time_s: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = Field(
        default=None, description="engage to success or failure [s]"
    )
    detail: str = Field(
        default="", max_length=256, description="what happened, e.g. which contact failed it"
    )
    object_position_m: Vector3 | None = Field(
        default=None, description="the task's object (cube) [m, Σ_MB]"
    )
    object_quaternion: Quaternion | None = None


class EmgModel(Message):
    """A trained grasp model handed to the running emg service (live calibration)."""

    skops_b64: Annotated[str, Field(max_length=8_000_000)]


#: Bins of a :class:`TimingHistogram`: bin i holds the values in [r**i, r**(i+1)) µs, r this ratio
#: (2 % wide: a percentile read from the bins is within 2 % of the values' own).
HISTOGRAM_BIN_RATIO = 1.02
#: Bin indices a histogram may carry: 0.01 µs to ~400 s (values outside go to the end bins).
HISTOGRAM_BINS = (-233, 1000)
HistogramBin = Annotated[int, Field(ge=HISTOGRAM_BINS[0], le=HISTOGRAM_BINS[1])]


class TimingHistogram(BaseModel):
    """Counts of durations [µs] in log-spaced bins (:data:`HISTOGRAM_BIN_RATIO`), only the bins
    that hold any: reports of many seconds add up to the distribution of all of them, so a
    percentile over a whole run is that of every value, not of the seconds' percentiles."""

    model_config = ConfigDict(extra="forbid")

    counts: dict[HistogramBin, UInt63] = Field(
        default_factory=dict, max_length=HISTOGRAM_BINS[1] - HISTOGRAM_BINS[0] + 1
    )


class LoopStats(BaseModel):
    """Timing of one periodic loop over the last reporting interval."""

    model_config = ConfigDict(extra="forbid")

    rate_hz: Finite
    period_p50_us: Finite
    jitter_p99_us: Finite = Field(description="p99 of |period - nominal| [µs]")
    overruns: UInt63 = Field(description="periods longer than 2x nominal")
    ticks: UInt63
    jitter_histogram_us: TimingHistogram = Field(
        default_factory=TimingHistogram,
        description="|period - nominal| [µs] of the interval's periods",
    )


class CounterKind(str, Enum):
    """What a counter counts, declared where it is defined (``common.counters``)."""

    COUNT = "count"  # traffic and events: no judgement
    LINK = "link"  # link quality (lost, late, bunched samples): a healthy wireless link has some
    FAULT = (
        "fault"  # something went wrong: a dropped, rejected or malformed message, a stale stream
    )


class ServiceStats(Message):
    """Counters and loop timing a service publishes about itself, about 1 Hz."""

    service: str
    status: str = Field(
        default="",
        pattern=r"^[A-Z_]{0,32}$",
        description="the service's status code: a member of its enum in schemas.status ('' none)",
    )
    counters: dict[str, int] = Field(default_factory=dict)
    counter_kinds: dict[str, CounterKind] = Field(
        default_factory=dict,
        description="declared kind of the counters that are not plain counts (absent: count)",
    )
    loops: dict[str, LoopStats] = Field(default_factory=dict)
    timings_us: dict[str, dict[str, Finite]] = Field(default_factory=dict)
    histograms_us: dict[str, TimingHistogram] = Field(
        default_factory=dict, description="the values of timings_us, by the same names"
    )


#: Every model that travels on the bus, by name (JSON Schema export, fuzz tests).
ALL_MESSAGES: dict[str, type[Message]] = {
    m.__name__: m
    for m in (
        ImuSample,
        EmgFrame,
        GripState,
        ArmIncrement,
        RobotTarget,
        RobotState,
        Command,
        OperatorTruth,
        TaskState,
        EmgModel,
        ServiceStats,
    )
}

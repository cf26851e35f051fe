"""A virtual desktop haptic device (Omega.7-like), held by the scripted operator
(``--interface haptic``).

The paper compares the armbands with an Omega.7: a desk-sized workspace (about 16 x 11 cm)
mapped to the robot's with a 100x amplification, which amplifies the operator's tremor. This
device performs the same task plans (``sim.task_operator``) through such a stylus:

Stylus
    Its frame is aligned with the robot base (as Σ_S is, P1). The hand moves it by the plan's TCP
    displacement divided by the mapping scale (``--scale``, 100 by default; the sync's scale must
    match), and turns it about the vertical by the plan's gripper yaw. Physiological hand tremor
    (8-12 Hz, ``tremor_rms_m`` per axis, a sum of sinusoids, deterministic given the seed) is
    added and, like the plan, amplified by the scale. Positions are quantised to the encoders'
    resolution (``resolution_m``, 0.01 mm: 1 mm at the robot).
Output
    The stylus pose at ``rate_hz`` (50 Hz, the bands' rate, so the sync sees the same stream as
    from the armbands), delivered ``latency_ms`` after sampling (USB), published as ArmIncrements
    (the stylus position as p_SW, its orientation as Q_F): the kinematics service is not needed.
    The gripper button is the grip (published as GripState with every pose; no EMG, no emg
    service). ENGAGE commands and ground truth (OperatorTruth: the stylus as it was, before
    quantisation) as from the virtual operator.
Timeline
    The same as the armband operator's (``sim.script``): the stylus rests at the
    workspace centre until the path starts, ENGAGE at 6, 6.5 and 7 s, so that both interfaces'
    trials are timed alike.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from common.device import Device, GripSample, PoseSample, Reading, ScriptCommand, TruthSample
from schemas.messages import CommandKind
from sim.script import ENGAGE_TIMES_S, PATH_START_S

if TYPE_CHECKING:
    from sim.task_operator import TaskPlan

#: The paper's amplification from the haptic workspace to the robot's.
HAPTIC_SCALE = 100.0


@dataclass(frozen=True)
class HapticParams:
    rate_hz: float = 50.0  # stylus samples published [Hz]
    latency_ms: float = 1.0  # sampling to delivery [ms]
    resolution_m: float = 1e-5  # position quantum of the encoders [m]
    tremor_rms_m: float = 5e-5  # physiological tremor at the stylus, RMS per axis [m]
    tremor_band_hz: tuple[float, float] = (8.0, 12.0)
    workspace_half_m: tuple[float, float, float] = (0.08, 0.08, 0.055)  # ±x, ±y, ±z [m]


class HandTremor:
    """Tremor of the hand holding the stylus: per axis, a sum of sinusoids in the tremor band."""

    COMPONENTS = 4

    def __init__(self, params: HapticParams, rng: np.random.Generator):
        self._freq_hz = rng.uniform(*params.tremor_band_hz, (3, self.COMPONENTS))
        self._phase = rng.uniform(0, 2 * np.pi, (3, self.COMPONENTS))
        self._amp_m = params.tremor_rms_m / np.sqrt(self.COMPONENTS / 2)

    def displacement(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        arg = 2 * np.pi * self._freq_hz[None] * t[:, None, None] + self._phase[None]
        return self._amp_m * np.sin(arg).sum(axis=2)


class HapticOperator(Device):
    """The scripted operator performing a task plan with the virtual haptic device."""

    name = "haptic"

    def __init__(
        self,
        plan: TaskPlan,
        scale: float = HAPTIC_SCALE,
        seed: int = 0,
        params: HapticParams = HapticParams(),
        clock: Callable[[], int] = time.time_ns,
    ):
        super().__init__()
        self.plan = plan
        self.scale = scale
        self.params = params
        self._clock = clock
        self.tremor = HandTremor(params, np.random.default_rng([seed, 2]))
        # a plan made in advance must fit the workspace; a closed-loop operator indexes (sim.human)
        reach = (
            np.abs(plan.displacement(np.linspace(0.0, plan.duration_s, 2000)) / scale).max(axis=0)
            if np.isfinite(plan.duration_s)
            else np.zeros(3)
        )
        if np.any(reach > params.workspace_half_m):
            raise ValueError(
                f"the plan needs ±{np.round(reach * 1000, 1)} mm of stylus "
                f"travel at scale {scale:g}, more than the workspace's "
                f"±{np.round(np.array(params.workspace_half_m) * 1000)} mm"
            )
        self._period_ns = int(1e9 / params.rate_hz)
        self._truth_period_ns = 10_000_000  # 100 Hz, as the virtual operator's
        self._latency_ns = int(params.latency_ms * 1e6)

    # -- the operator's hand ----------------------------------------------------------------------
    def stylus_pose(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """True stylus positions [m] ((n, 3), workspace centre = 0) and orientations ((n, 4)) at
        times ``t_s`` [s from the operator's start]."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        path_t = t - PATH_START_S
        position = self.plan.displacement(path_t) / self.scale + self.tremor.displacement(t)
        quaternion = Rotation.from_euler("z", self.plan.yaw(path_t)[:, None]).as_quat(
            scalar_first=True
        )
        return position, np.atleast_2d(quaternion)

    def button(self, t_s) -> np.ndarray:
        return self.plan.grip(np.atleast_1d(np.asarray(t_s, dtype=float)) - PATH_START_S)

    def measure(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the device reports at times ``t_s``: positions quantised to the encoders'
        resolution [m], orientations and the button."""
        position, quaternion = self.stylus_pose(t_s)
        resolution = self.params.resolution_m
        return np.round(position / resolution) * resolution, quaternion, self.button(t_s)

    # -- Device -----------------------------------------------------------------------------------
    def connect(self) -> None:
        self.t0_ns = self._clock()
        self._next_sample = 0
        self._next_truth = 0
        self._next_command = 0
        self.is_connected = True

    def _sample_ns(self, k: int) -> int:
        return self.t0_ns + k * self._period_ns

    def next_due_ns(self) -> int | None:
        if not self.is_connected:
            return None
        due = [
            self._sample_ns(self._next_sample) + self._latency_ns,
            self.t0_ns + self._next_truth * self._truth_period_ns,
        ]
        if self._next_command < len(ENGAGE_TIMES_S):
            due.append(self.t0_ns + int(ENGAGE_TIMES_S[self._next_command] * 1e9))
        return min(due)

    def read(self) -> Reading:
        now = self._clock()
        reading = Reading()
        stamps = []
        while self._sample_ns(self._next_sample) + self._latency_ns <= now:
            stamps.append(self._sample_ns(self._next_sample))
            self._next_sample += 1
        if stamps:
            t = (np.array(stamps) - self.t0_ns) / 1e9
            measured, quaternion, closed = self.measure(t)
            for i, stamp in enumerate(stamps):
                reading.poses.append(PoseSample(stamp, measured[i], quaternion[i]))
                reading.grips.append(GripSample(stamp, bool(closed[i])))
        truth = []
        while self.t0_ns + self._next_truth * self._truth_period_ns <= now:
            truth.append(self.t0_ns + self._next_truth * self._truth_period_ns)
            self._next_truth += 1
        if truth:
            t = (np.array(truth) - self.t0_ns) / 1e9
            position, quaternion = self.stylus_pose(t)
            closed = self.button(t)
            reading.truth.extend(
                TruthSample(s, position[i], quaternion[i], bool(closed[i]))
                for i, s in enumerate(truth)
            )
        while self._next_command < len(ENGAGE_TIMES_S):
            stamp = self.t0_ns + int(ENGAGE_TIMES_S[self._next_command] * 1e9)
            if stamp > now:
                break
            reading.commands.append(ScriptCommand(stamp, CommandKind.ENGAGE))
            self._next_command += 1
        return reading

    def disconnect(self) -> None:
        self.is_connected = False

"""The closed-loop operator (``sim.human``) wearing the armbands or holding the haptic stylus.

- armbands: the virtual operator's script (calibration pose with its squeeze, engage at 6 s) with
  the operator's hand path as the wrist's path, engaging with the home TCP mapped to the wrist
  (``sim.task_operator.armband_start_m``), and the EMG of a real participant's squeezes and rests
  following the operator's grip (``sim.recorded_emg``) through the same sensor and Bluetooth model;
- haptic: the Omega.7-like stylus (``sim.haptic``) moved by the hand path (the hand believes the
  paper's 100x), its button the grip, indexing through the clutch when the hand would leave the
  device's workspace.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from common.arm_model import ArmModel
from common.task_layout import TASKS, layout
from sim.haptic import HAPTIC_SCALE, HapticOperator
from sim.human import ClosedLoopOperator, HandPath, OperatorParams, stylus, wrist
from sim.profile import SensorProfile
from sim.recorded_emg import RecordedEmg
from sim.script import FIST_END_S, PATH_START_S, REST_END_S, START_BOX_M, OperatorScript
from sim.task_operator import armband_start_m, home_tcp_m
from sim.virtual import VirtualOperator


@dataclass(frozen=True)
class PersonScript(OperatorScript):
    """The virtual operator's script with the closed-loop operator's hand path and grip."""

    def grip_intent(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        calibration = (t >= REST_END_S) & (t < FIST_END_S)
        return calibration | self.path.grip(t - PATH_START_S)


class ArmbandPerson(VirtualOperator):
    """The virtual operator with real recorded EMG
    (development participant) instead of synthetic."""

    def __init__(self, script: PersonScript, profile: SensorProfile | str, seed: int, **kwargs):
        super().__init__(script, profile, seed, **kwargs)
        self._emg = RecordedEmg(np.random.default_rng([seed, 7]))


@dataclass(frozen=True)
class StylusPlan:
    """A hand path as HapticOperator's plan: the stylus moves the hand path itself (the device
    divides a plan by its scale, so the plan is the hand path times it)."""

    path: HandPath
    scale: float
    duration_s: float = float("inf")

    def displacement(self, t_s) -> np.ndarray:
        return self.path.displacement(t_s) * self.scale

    def yaw(self, t_s) -> np.ndarray:
        return self.path.yaw(t_s)

    def grip(self, t_s) -> np.ndarray:
        return self.path.grip(t_s)


def person(
    task: str,
    interface: str,
    seed: int,
    profile: str = "paper",
    params: OperatorParams = OperatorParams(),
    scale: float | None = None,
    clock: Callable[[], int] = time.time_ns,
):
    """(device, operator) of trial ``seed``: the simulated interface and the person driving it
    (``clock``: the devices' time [ns])."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose from {', '.join(TASKS)}")
    rng = np.random.default_rng([TASKS.index(task), seed, 3])
    home = home_tcp_m()
    if interface == "armband":
        operator = ClosedLoopOperator(layout(task, seed), wrist(params), home, rng, params)
        arm = ArmModel()
        script = PersonScript(arm, operator.path, armband_start_m(home, scale or 1.0) - START_BOX_M)
        return ArmbandPerson(script, profile, seed, clock=clock), operator
    if interface == "haptic":
        scale = scale or HAPTIC_SCALE
        operator = ClosedLoopOperator(layout(task, seed), stylus(scale, params), home, rng, params)
        return HapticOperator(StylusPlan(operator.path, scale), scale, seed, clock=clock), operator
    raise ValueError(f"unknown interface {interface!r}; choose armband or haptic")

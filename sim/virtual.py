"""The virtual operator: a simulated person wearing both armbands, following a script.

It drives the whole stack without hardware: the person's arm (``sim.body.Body``: their own segment
lengths, a shoulder that rises with the upper arm and sways with the trunk, pronation, tremor)
follows the script (``sim.script``), each band measures its segment through ``sim.sensor_model``
(heading offset and drift, fusion tilt, mount roll and tilt, strap slips, noise, quantisation) on
its own sample clock, over the ``BluetoothLink``; what the host receives is stamped **on arrival**
with the host clock, as the Myo driver stamps its notifications. The forearm band's EMG comes from
``sim.emg_synth``; the undelayed ground truth (``OperatorTruth``) goes to the benches and the
viewer only. Every timing and parameter: docs/virtual-operator.md and ``sim.profile.SensorProfile``.

Everything is deterministic given ``--seed``: each random process has its own generator, and
samples are generated in time order regardless of how often :meth:`VirtualOperator.read` is called.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from common.arm_model import ArmModel, ArmSide
from common.counters import Counters
from common.device import BandSample, Device, EmgChunk, Reading, ScriptCommand, TruthSample
from schemas.messages import Band, CommandKind
from sim.body import Body, BodyPose, true_arm
from sim.emg_synth import EMG_RATE_HZ, EmgSynth
from sim.laterality import MirroredScript, mirror_positions, mirror_quaternions, mirrored_muscles
from sim.paths import FreehandPath, load_path_csv, shape_path
from sim.profile import SensorProfile, resolve_profile
from sim.script import ENGAGE_TIMES_S, OperatorScript
from sim.sensor_model import BandImu, BluetoothLink

TRUTH_PERIOD_NS = 10_000_000  # 100 Hz
EMG_FRAME_SAMPLES = 2
EMG_SAMPLE_NS = int(1e9 / EMG_RATE_HZ)
#: The simulation runs ahead of the clock in blocks of this much source time [ns] (vectorised
#: arm IK and sensor model per block). Every delivery lies after its sampling, so everything due
#: before the simulated horizon is known and :meth:`VirtualOperator.next_due_ns` is exact.
BLOCK_NS = 100_000_000
#: The horizon is kept at least this far ahead of the clock [ns].
MIN_LOOKAHEAD_NS = 20_000_000


def make_script(
    arm: ArmModel, shape: str = "square", path_csv: Path | None = None
) -> OperatorScript:
    """The operator's script for a shape, or for a wrist path CSV (which then wins)."""
    if path_csv is not None:
        script = OperatorScript(arm, load_path_csv(path_csv))
    else:
        start_offset, path = shape_path(shape)
        script = OperatorScript(arm, FreehandPath(path), start_offset)
    script.check_reachable()
    return script


class VirtualOperator(Device):
    """Simulated bands, EMG, ground truth and clutch commands of the scripted operator."""

    name = "virtual"
    COUNTERS = Counters(link=["bt_lost_*", "bt_bunched_*"])

    def __init__(
        self,
        script: OperatorScript,
        profile: SensorProfile | str = "paper",
        seed: int = 0,
        clock: Callable[[], int] = time.time_ns,
        arm_side: ArmSide = "right",
    ):
        """``arm_side``: the arm the person wears the bands on; a left arm is the mirror image of
        a right one drawing the mirrored path (``sim.laterality``), the script stays in Σ_S."""
        super().__init__()
        if arm_side not in ("right", "left"):
            raise ValueError(f"arm_side must be right or left, got {arm_side!r}")
        self.arm_side = arm_side
        self._left = arm_side == "left"
        self.profile = resolve_profile(profile)
        self._clock = clock
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(11)]
        if isinstance(
            script.path, FreehandPath
        ):  # a shape drawn in the air: this operator's wander
            script = replace(script, path=script.path.with_wander(rngs[8]))
        # The person: their own segment lengths (the script's are what the kinematics is told).
        self.script = replace(script, arm=true_arm(script.arm, self.profile, rngs[9]))
        self.body = Body(
            MirroredScript(self.script) if self._left else self.script, self.profile, rngs[6]
        )
        self.imus = {
            Band.UPPER: BandImu(self.profile, rngs[0]),
            Band.FOREARM: BandImu(self.profile, rngs[1]),
        }
        self._links = {
            Band.UPPER: BluetoothLink(self.profile, rngs[2]),
            Band.FOREARM: BluetoothLink(self.profile, rngs[3]),
            "emg": BluetoothLink(self.profile, rngs[4]),
        }
        self._emg = EmgSynth(rngs[5])
        self.phase_ns = {
            band: int(rngs[7].uniform(0.0, self.profile.max_phase_ms) * 1e6) for band in Band
        }
        # Each band samples on its own clock, a little off the host's (and unknown to the pipeline).
        drift = rngs[10].uniform(-1, 1, 2) * self.profile.clock_drift_ppm * 1e-6
        self.sample_period_ns = {
            band: self.profile.imu_period_ns * (1.0 + d) for band, d in zip(Band, drift)
        }
        self.t0_ns = 0
        self._heap: list[tuple[int, int, str, object]] = []  # (delivery ns, tie-break, kind, item)
        self._order = itertools.count()

    # -- Device -------------------------------------------------------------------------------
    def connect(self) -> None:
        self.t0_ns = self._clock()
        self._horizon_ns = self.t0_ns  # everything sampled before this is simulated
        self._next = {
            Band.UPPER: 0,
            Band.FOREARM: 0,
            "emg": 0,
            "truth": 0,
        }  # next event index per stream
        self._next_command = 0
        self._heap.clear()
        self.is_connected = True

    def read(self) -> Reading:
        now = self._clock()
        while self._horizon_ns <= now + MIN_LOOKAHEAD_NS:
            self._simulate_block(self._horizon_ns + BLOCK_NS)
        reading = Reading()
        lists = {
            "imu": reading.imu,
            "emg": reading.emg,
            "truth": reading.truth,
            "command": reading.commands,
        }
        while self._heap and self._heap[0][0] <= now:
            _, _, kind, item = heapq.heappop(self._heap)
            # What the host receives is stamped on arrival, by the host's clock, as the Myo driver
            # does; the true sampling instant stays in the world.
            if kind == "imu":
                item = BandSample(item[0], now, item[1])
            elif kind == "emg":
                item = EmgChunk(now, item, EMG_RATE_HZ)
            lists[kind].append(item)
        return reading

    def next_due_ns(self) -> int | None:
        if not self.is_connected:
            return None
        return min(self._heap[0][0], self._horizon_ns) if self._heap else self._horizon_ns

    def disconnect(self) -> None:
        self.is_connected = False

    def counters(self) -> dict[str, int]:
        out = {}
        for name, link in self._links.items():
            label = name.value if isinstance(name, Band) else name
            out[f"bt_lost_{label}"] = link.lost
            out[f"bt_bunched_{label}"] = link.bunched
        return out

    # -- the simulation -----------------------------------------------------------------------
    def t_s(self, ts_ns: int | np.ndarray):
        """Seconds since the operator's start."""
        return (np.asarray(ts_ns) - self.t0_ns) / 1e9

    def true_pose(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Wrist reached [m], Q_U and the hand's Q_F (pronation included) in Σ_S at times ``t_s``
        (n,)."""
        pose = self.body.pose(t_s)
        if self._left:
            return (
                mirror_positions(pose.wrist_m),
                mirror_quaternions(pose.q_upper),
                mirror_quaternions(pose.q_hand),
            )
        return pose.wrist_m, pose.q_upper, pose.q_hand

    def _push(self, delivery_ns: int, kind: str, item) -> None:
        heapq.heappush(self._heap, (delivery_ns, next(self._order), kind, item))

    def _take(self, stream, first_ns: int, period_ns: float, end_ns: int) -> np.ndarray:
        """Timestamps [ns] of a periodic stream's next events before ``end_ns``; advances it."""
        k0 = self._next[stream]
        k1 = max(k0, int(np.ceil((end_ns - first_ns) / period_ns)))  # count of events before end_ns
        self._next[stream] = k1
        return first_ns + np.round(np.arange(k0, k1) * period_ns).astype(np.int64)

    def _split_poses(self, stamps: dict) -> dict:
        """The body at each stream's timestamps [ns] (one call for all): stream -> BodyPose."""
        all_ts = np.concatenate(list(stamps.values()))
        if not len(all_ts):
            return {}
        bounds = np.cumsum([len(ts) for ts in stamps.values()])[:-1]
        pose = self.body.pose(self.t_s(all_ts))
        fields = {name: np.split(value, bounds) for name, value in vars(pose).items()}
        return {
            name: BodyPose(**{f: parts[i] for f, parts in fields.items()})
            for i, name in enumerate(stamps)
        }

    def _simulate_block(self, end_ns: int) -> None:
        """Simulate everything sampled in [horizon, end_ns) and queue it by delivery time."""
        # the arm's pose at every band and truth instant of the block, in one vectorised call
        stamps = {
            band: self._take(
                band, self.t0_ns + self.phase_ns[band], self.sample_period_ns[band], end_ns
            )
            for band in Band
        }
        stamps["truth"] = self._take("truth", self.t0_ns, TRUTH_PERIOD_NS, end_ns)
        poses = self._split_poses(stamps)
        for band in Band:
            ts = stamps[band]
            if not len(ts):
                continue
            pose, upper = poses[band], band is Band.UPPER
            accel = None
            if self.profile.tilt_error_gain:
                accel = self.body.band_accelerations(self.t_s(ts))[0 if upper else 1]
            measured = self.imus[band].measure(
                self.t_s(ts), pose.q_upper_band if upper else pose.q_forearm_band, accel
            )
            if self._left:
                measured = mirror_quaternions(measured)
            for stamp, q in zip(ts.tolist(), measured):
                for delivery, sample in self._links[band].send(stamp, (band, q)):
                    self._push(delivery, "imu", sample)
        # A frame is stamped with its last sample's time and sent when that sample is taken.
        frame_ts = self._take(
            "emg",
            self.t0_ns + (EMG_FRAME_SAMPLES - 1) * EMG_SAMPLE_NS,
            EMG_FRAME_SAMPLES * EMG_SAMPLE_NS,
            end_ns,
        )
        if len(frame_ts):
            first_sample = (self._next["emg"] - len(frame_ts)) * EMG_FRAME_SAMPLES
            t = (first_sample + np.arange(len(frame_ts) * EMG_FRAME_SAMPLES)) / EMG_RATE_HZ
            samples = self._emg.generate(self.script.grip_intent(t))
            if self._left:
                samples = samples[:, mirrored_muscles(samples.shape[1])]
            samples = samples.reshape(len(frame_ts), EMG_FRAME_SAMPLES, -1)
            for stamp, frame in zip(frame_ts.tolist(), samples):
                for delivery, chunk in self._links["emg"].send(stamp, frame):
                    self._push(delivery, "emg", chunk)
        truth_ts = stamps["truth"]
        if len(truth_ts):
            pose = poses["truth"]
            wrist, hand = pose.wrist_m, pose.q_hand
            if self._left:
                wrist, hand = mirror_positions(wrist), mirror_quaternions(hand)
            intent = self.script.grip_intent(self.t_s(truth_ts))
            for i, stamp in enumerate(truth_ts.tolist()):
                self._push(stamp, "truth", TruthSample(stamp, wrist[i], hand[i], bool(intent[i])))
        while self._next_command < len(ENGAGE_TIMES_S):
            stamp = self.t0_ns + int(ENGAGE_TIMES_S[self._next_command] * 1e9)
            if stamp >= end_ns:
                break
            self._next_command += 1
            self._push(stamp, "command", ScriptCommand(stamp, CommandKind.ENGAGE))
        self._horizon_ns = end_ns

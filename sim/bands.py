"""The virtual operator wearing two simulated Myo bands, played as hardware over the local radio.

``python -m sim --bands-listen tcp/127.0.0.1:PORT`` runs this instead of handing the bus the
operator's samples: the operator's band orientations and EMG become Myo notification bytes of two
:class:`~sim.myo_band.SimulatedMyo` on a :class:`~sim.band_radio.BandRadio`, and the ingest
service reads them with the real bands' driver (``--source myo --radio tcp/...``), stamping their
arrival itself. On the bus this process publishes only what no band gives: the ground truth
(``truth/operator``, for benches and the viewer) and the script's clutch commands, as the service
``sim`` (the ingest is the bands' publisher).

What the hardware adds to the operator (whose own Bluetooth model is switched off here: the radio
is the link):
- **the band's clock**: the bands sample on a clock running ``clock_ppm`` fast against the host's
  (a crystal's tolerance; the pipeline is not told);
- **connection events** and their bunching, the negotiated interval, one connect at a time
  (``sim.band_radio``);
- the script starts when a central streams from both bands (``started``): the person waits for
  the bands to be ready;
- the band worn on the upper arm is shaken when the person is asked to (``shake``: the
  ``teleop bands assign`` prompt; a ±30° wiggle at 3 Hz about the band's axis for 3 s, from 1 s
  after both bands stream, every 8 s), the pair may be worn swapped (``swapped``: the band
  assigned to the upper arm sits on the forearm), and the batteries drain.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from common.arm_model import ArmSide
from common.device import Device, Reading
from common.myo_protocol import FirmwareVersion
from common.quaternion import from_rotation, to_rotation
from schemas.messages import Band
from sim.band_radio import BandRadio, RadioParams
from sim.myo_band import SimulatedMyo
from sim.profile import SensorProfile, get_profile
from sim.script import OperatorScript
from sim.virtual import VirtualOperator

#: The simulated pair's addresses (a Myo's public address block is Thalmic's).
UPPER_ADDRESS = "E0:6A:11:00:00:01"
FOREARM_ADDRESS = "E0:6A:11:00:00:02"
#: A person's reaction to the prompt, how long and how often they shake [s], how much [deg, Hz].
SHAKE_DELAY_S, SHAKE_S, SHAKE_EVERY_S = 1.0, 3.0, 8.0
SHAKE_DEG, SHAKE_HZ = 30.0, 3.0
#: White noise of the bands' gyroscopes, per axis [deg/s]
#: (MEMS gyroscopes of the Myo's class: ~0.5-1).
GYRO_NOISE_DPS = 0.7


@dataclass(frozen=True)
class BandsParams:
    """The simulated hardware around the virtual operator."""

    clock_ppm: float = 40.0  # the bands' sample clock runs this much fast [ppm]
    battery_drain_s: float = 300.0  # one percent of battery per this many seconds [s]
    shake: bool = False  # shake the upper-arm band when both stream (teleop bands assign)
    swapped: bool = False  # the band with the upper address is worn on the forearm
    firmware: tuple[int, int, int, int] = (1, 5, 1970, 2)  # major, minor, patch, hardware revision


def no_link(operator_profile):
    """The operator's sensor profile without its Bluetooth model and sample clock (the radio is the
    link, and the bands keep their own clock)."""
    return operator_profile.model_copy(
        update=dict(
            base_latency_ms=0.0,
            jitter_mean_ms=0.0,
            jitter_max_ms=0.0,
            connection_interval_ms=0.0,
            bunch_probability=0.0,
            loss_probability=0.0,
            clock_drift_ppm=0.0,
        )
    )


class SimulatedBands(Device):
    """Feeds the operator's samples to two simulated bands;
    :meth:`read` returns only truth and commands."""

    name = "sim-bands"

    def __init__(
        self,
        script: OperatorScript,
        profile: SensorProfile | str = "paper",
        seed: int = 0,
        endpoint: str = "tcp/127.0.0.1:0",
        params: BandsParams = BandsParams(),
        radio: RadioParams = RadioParams(),
        arm_side: ArmSide = "right",
    ):
        super().__init__()
        profile = get_profile(profile) if isinstance(profile, str) else profile
        self.operator = VirtualOperator(
            script, no_link(profile), seed, clock=self._band_clock, arm_side=arm_side
        )
        self.params = params
        firmware = FirmwareVersion(*params.firmware)
        self.bands = {
            Band.UPPER: SimulatedMyo(UPPER_ADDRESS, "Myo", -58, 87, firmware),
            Band.FOREARM: SimulatedMyo(FOREARM_ADDRESS, "Myo", -64, 71, firmware),
        }
        # which band sits on which segment
        self.worn = (
            {Band.UPPER: self.bands[Band.FOREARM], Band.FOREARM: self.bands[Band.UPPER]}
            if params.swapped
            else dict(self.bands)
        )
        # switched on: the bands advertise and accept connections from now (before the process's
        # --wait-for is met); the person's script starts later, at the first read() that finds
        # both bands streaming
        self.radio = BandRadio(list(self.bands.values()), endpoint, radio).start()
        self._rng = np.random.default_rng(seed + 7919)
        self._battery0 = {band: b.battery_pct for band, b in self.bands.items()}
        self._t0_host_ns = 0

    @property
    def endpoint(self) -> str:
        return self.radio.endpoint

    def _band_clock(self) -> int:
        """The bands' clock [ns]: the host's, running ``clock_ppm`` fast since the start."""
        now = time.time_ns()
        return now + int((now - self._t0_host_ns) * self.params.clock_ppm * 1e-6)

    def _host_ns(self, band_ns: int) -> int:
        return self._t0_host_ns + int(
            (band_ns - self._t0_host_ns) / (1 + self.params.clock_ppm * 1e-6)
        )

    def connect(self) -> None:
        self.is_connected = True

    @property
    def started(self) -> bool:
        """The person's script runs once a central streams from both bands (the person waits for
        the bands to be ready, so the script's calibration phases are seen from their start)."""
        return self.operator.is_connected

    def read(self) -> Reading:
        if not self.started:
            if not all(b.streaming_imu for b in self.bands.values()):
                return Reading()
            self._t0_host_ns = time.time_ns()
            self.operator.connect()
        raw = self.operator.read()
        t_op = self.operator.t_s
        if raw.imu:
            t = np.asarray(t_op(np.array([s.source_ts_ns for s in raw.imu])), dtype=float)
            gyro = self._gyro_dps([s.band for s in raw.imu], t)
            for s, ti, g in zip(raw.imu, t.tolist(), gyro):
                self.worn[s.band].sample_imu(self._shaken(s.band, ti, s.quaternion), g)
        for chunk in raw.emg:
            self.worn[Band.FOREARM].sample_emg(chunk.samples)
            # the band on the upper arm, if EMG is asked of it, hears only a quiet biceps
            self.worn[Band.UPPER].sample_emg(
                np.round(self._rng.normal(0.0, 2.0, chunk.samples.shape)).astype(np.int8)
            )
        elapsed_s = (time.time_ns() - self._t0_host_ns) / 1e9
        for band, b in self.bands.items():
            b.set_battery(
                max(0, self._battery0[band] - int(elapsed_s / self.params.battery_drain_s))
            )
        out = Reading(
            truth=[replace(t, source_ts_ns=self._host_ns(t.source_ts_ns)) for t in raw.truth],
            commands=[replace(c, source_ts_ns=self._host_ns(c.source_ts_ns)) for c in raw.commands],
        )
        return out

    def _gyro_dps(self, bands: list[Band], t_s: np.ndarray) -> np.ndarray:
        """Each sample's segment's true angular velocity in its own frame [deg/s] (shake included),
        plus the gyroscope's white noise (GYRO_NOISE_DPS per axis); (n, 3), one call for all."""
        dt = 0.005
        _, q_u, q_f = self.operator.true_pose(np.concatenate([t_s - dt, t_s]))
        upper = np.array([b is Band.UPPER for b in bands])
        q = np.where(np.concatenate([upper, upper])[:, None], q_u, q_f)
        n = len(t_s)
        if self.params.shake:
            q = np.array(
                [
                    self._shaken(b, t, qi)
                    for b, t, qi in zip(bands + bands, np.concatenate([t_s - dt, t_s]), q)
                ]
            )
        r0, r1 = to_rotation(q[:n]), to_rotation(q[n:])
        return np.degrees((r0.inv() * r1).as_rotvec() / dt) + self._rng.normal(
            0.0, GYRO_NOISE_DPS, (n, 3)
        )

    def _shaken(self, band: Band, t_s: float, q: np.ndarray) -> np.ndarray:
        """The band on the upper arm, shaken from SHAKE_DELAY_S after the script starts
        (t_s = 0)."""
        if not self.params.shake or band is not Band.UPPER:
            return q
        phase = (t_s - SHAKE_DELAY_S) % SHAKE_EVERY_S
        if t_s < SHAKE_DELAY_S or phase > SHAKE_S:
            return q
        wiggle = Rotation.from_euler(
            "x", SHAKE_DEG * np.sin(2 * np.pi * SHAKE_HZ * phase), degrees=True
        )
        return from_rotation(to_rotation(q) * wiggle)

    def next_due_ns(self) -> int | None:
        if not self.started:
            return None  # poll for both bands streaming
        due = self.operator.next_due_ns()
        return None if due is None else self._host_ns(due)

    def disconnect(self) -> None:
        self.operator.disconnect()
        self.radio.stop()
        self.is_connected = False

    def counters(self) -> dict[str, int]:
        out = {f"radio_{k}": v for k, v in self.radio.counts.items()}
        for band, b in self.bands.items():
            out.update({f"band_{band.value}_{k}": v for k, v in b.counts.items()})
        return out

"""Every parameter of the simulated person, bands and Bluetooth links, in one documented model.

Profiles (``PROFILES``):

- ``ideal``: exact quaternions, rigid arm of the typed lengths, fixed shoulder, exact 50 Hz,
  no delay.
- ``paper``: what the paper's hardware (two Myo bands over Bluetooth LE) plausibly saw, on the
  idealised arm: heading offsets and drift, white noise, quantisation, tremor, Bluetooth timing.
- ``worn``: ``paper`` with each band also turned about its limb by up to ±30°.
- ``realistic``: every error source of a real arm and band at its typical published magnitude
  (sources, figures and how each enters: ``docs/tracking.md``, "Error sources").
- ``harsh``: the same sources at the upper end of the published ranges.

A profile file (``--sensor-profile FILE``, YAML or JSON) holds a mapping of these fields; ``base``
names the built-in profile that gives the fields the file leaves out (default ``ideal``). An
unknown field or a value out of its range is refused with the field's name.
"""

from __future__ import annotations

import json
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator


class SensorProfile(BaseModel):
    """The world's parameters, with units. Ranges are what the model can represent,
    not what is likely."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = "custom"

    # -- the band's IMU and its own orientation fusion
    imu_rate_hz: float = Field(50.0, gt=1.0, le=1000.0, description="band sampling rate [Hz]")
    max_phase_ms: float = Field(
        0.0, ge=0.0, le=1000.0, description="each band's sampling phase, uniform in [0, max) [ms]"
    )
    clock_drift_ppm: float = Field(
        0.0,
        ge=0.0,
        le=20000.0,
        description="band sample clock rate error w.r.t. "
        "the host's, uniform in ±max per band [ppm]",
    )
    max_yaw_offset_deg: float = Field(
        0.0,
        ge=0.0,
        le=180.0,
        description="unknown heading of each band's Σ_I, uniform in ±max [deg]",
    )
    yaw_drift_deg_per_min: float = Field(
        0.0,
        ge=0.0,
        le=60.0,
        description="residual gyro bias: heading drift rate, random sign per band [deg/min]",
    )
    yaw_random_walk_deg_per_sqrt_min: float = Field(
        0.0, ge=0.0, le=10.0, description="heading random walk [deg/√min]"
    )
    orientation_noise_deg: float = Field(
        0.0, ge=0.0, le=10.0, description="white orientation noise, std per axis, band frame [deg]"
    )
    quantise: bool = Field(False, description="round quaternions to int16 / 16384 like the Myo")
    tilt_error_gain: float = Field(
        0.0,
        ge=0.0,
        le=2.0,
        description="fraction of the apparent tilt atan(a_lin/g) a sustained linear acceleration "
        "puts into the band's fused orientation (1: a complementary filter's steady state)",
    )
    tilt_error_time_constant_s: float = Field(
        1.0,
        gt=0.0,
        le=100.0,
        description="time constant of the fusion's accelerometer correction [s]",
    )

    # -- how each band sits on its limb
    max_mount_roll_deg: float = Field(
        0.0,
        ge=0.0,
        le=180.0,
        description="band turned about its limb's axis, uniform in ±max per band [deg]",
    )
    max_mount_tilt_deg: float = Field(
        0.0,
        ge=0.0,
        le=30.0,
        description="band's x axis tilted off its limb's axis (the limb tapers), uniform in ±max "
        "about the band's y axis [deg]",
    )
    upper_axial_follow: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="fraction of the humerus' axial "
        "rotation the upper-arm band follows (soft tissue)",
    )
    forearm_pronation_follow: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="fraction of the wrist's pronation-supination the forearm band sees",
    )
    strap_slips_per_min: float = Field(
        0.0,
        ge=0.0,
        le=60.0,
        description="rate of strap slips, each a step in the band's roll [1/min]",
    )
    strap_slip_deg: float = Field(
        0.0, ge=0.0, le=45.0, description="std of a slip's roll step [deg]"
    )

    # -- the person
    segment_length_error_mm: float = Field(
        0.0,
        ge=0.0,
        le=50.0,
        description="std of the difference between each true segment length and the "
        "one given to the kinematics (tape measure) [mm]",
    )
    shoulder_rise_mm_per_deg: float = Field(
        0.0,
        ge=0.0,
        le=3.0,
        description="rise of the shoulder centre per degree of upper-arm elevation above "
        "the reference pose's (scapulohumeral rhythm), typical [mm/deg]",
    )
    shoulder_rise_spread_mm_per_deg: float = Field(
        0.0,
        ge=0.0,
        le=3.0,
        description="person-to-person spread of that rise, uniform in ±spread [mm/deg]",
    )
    trunk_sway_mm: float = Field(
        0.0,
        ge=0.0,
        le=100.0,
        description="trunk sway at the shoulder, RMS per horizontal axis [mm]",
    )
    trunk_sway_band_hz: tuple[float, float] = Field(
        (0.1, 0.5), description="its frequency band [Hz]"
    )
    pronation_rms_deg: float = Field(
        0.0,
        ge=0.0,
        le=60.0,
        description="the wrist's pronation-supination wander while drawing, RMS [deg]",
    )
    calibration_pose_deg: float = Field(
        0.0,
        ge=0.0,
        le=20.0,
        description="std per axis of each segment's deviation from the reference pose "
        "while the person holds it [deg]",
    )
    hand_drift_mm: float = Field(
        0.0,
        ge=0.0,
        le=50.0,
        description="slow drift of the hand (0.05-0.3 Hz) on every axis, holds included: a hand "
        "that does not stop dead, RMS [mm]",
    )
    tremor_rms_mm: float = Field(
        0.0, ge=0.0, le=20.0, description="physiological tremor at the wrist, RMS per axis [mm]"
    )
    tremor_band_hz: tuple[float, float] = Field((8.0, 12.0), description="its frequency band [Hz]")

    # -- the Bluetooth link
    base_latency_ms: float = Field(
        0.0, ge=0.0, le=1000.0, description="fixed delivery delay, sampling to host arrival [ms]"
    )
    jitter_mean_ms: float = Field(
        0.0, ge=0.0, le=1000.0, description="mean of the exponential extra delay [ms]"
    )
    jitter_max_ms: float = Field(0.0, ge=0.0, le=1000.0, description="cap of the extra delay [ms]")
    connection_interval_ms: float = Field(
        0.0,
        ge=0.0,
        le=4000.0,
        description="BLE connection interval: notifications reach the host only at "
        "connection events, this far apart (0: any time) [ms]",
    )
    bunch_probability: float = Field(
        0.0, ge=0.0, le=1.0, description="a sample waits and arrives with the next one"
    )
    loss_probability: float = Field(0.0, ge=0.0, lt=1.0, description="a sample never arrives")

    @model_validator(mode="after")
    def _bands_ordered(self) -> SensorProfile:
        for name in ("trunk_sway_band_hz", "tremor_band_hz"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi <= 100.0:
                raise ValueError(
                    f"{name} must be (low, high) with 0 < low <= high <= 100 Hz, got ({lo}, {hi})"
                )
        return self

    @property
    def imu_period_ns(self) -> int:
        return int(round(1e9 / self.imu_rate_hz))

    def with_changes(self, **changes) -> SensorProfile:
        """A copy with ``changes`` applied, validated like a file."""
        return SensorProfile.model_validate({**self.model_dump(), **changes})


_PAPER = dict(
    max_phase_ms=20.0,
    max_yaw_offset_deg=30.0,
    yaw_drift_deg_per_min=0.5,
    yaw_random_walk_deg_per_sqrt_min=0.1,
    orientation_noise_deg=0.3,
    quantise=True,
    tremor_rms_mm=0.3,
    base_latency_ms=8.0,
    jitter_mean_ms=6.0,
    jitter_max_ms=40.0,
    bunch_probability=0.03,
    loss_probability=0.01,
)
#: Typical published magnitudes; docs/tracking.md ("Error sources") gives each one's source.
_REALISTIC = dict(
    max_phase_ms=20.0,
    clock_drift_ppm=1000.0,
    max_yaw_offset_deg=30.0,
    yaw_drift_deg_per_min=1.0,
    yaw_random_walk_deg_per_sqrt_min=0.2,
    orientation_noise_deg=0.2,
    quantise=True,
    tilt_error_gain=1.0,
    tilt_error_time_constant_s=1.0,
    max_mount_roll_deg=10.0,
    max_mount_tilt_deg=4.0,
    upper_axial_follow=0.7,
    forearm_pronation_follow=0.5,
    strap_slips_per_min=0.5,
    strap_slip_deg=3.0,
    segment_length_error_mm=10.0,
    shoulder_rise_mm_per_deg=0.5,
    shoulder_rise_spread_mm_per_deg=0.2,
    trunk_sway_mm=3.0,
    pronation_rms_deg=5.0,
    calibration_pose_deg=3.0,
    hand_drift_mm=2.0,
    tremor_rms_mm=0.15,
    base_latency_ms=8.0,
    jitter_mean_ms=6.0,
    jitter_max_ms=40.0,
    connection_interval_ms=7.5,
    bunch_probability=0.03,
    loss_probability=0.01,
)
_HARSH = dict(
    _REALISTIC,
    clock_drift_ppm=10000.0,
    yaw_drift_deg_per_min=3.0,
    yaw_random_walk_deg_per_sqrt_min=0.5,
    orientation_noise_deg=0.5,
    tilt_error_time_constant_s=0.3,
    max_mount_roll_deg=20.0,
    max_mount_tilt_deg=8.0,
    upper_axial_follow=0.5,
    forearm_pronation_follow=0.3,
    strap_slips_per_min=2.0,
    strap_slip_deg=8.0,
    segment_length_error_mm=20.0,
    shoulder_rise_mm_per_deg=0.8,
    shoulder_rise_spread_mm_per_deg=0.3,
    trunk_sway_mm=8.0,
    pronation_rms_deg=10.0,
    calibration_pose_deg=6.0,
    hand_drift_mm=5.0,
    tremor_rms_mm=0.5,
    base_latency_ms=10.0,
    jitter_mean_ms=12.0,
    jitter_max_ms=80.0,
    connection_interval_ms=15.0,
    bunch_probability=0.08,
    loss_probability=0.03,
)

PROFILES: dict[str, SensorProfile] = {
    "ideal": SensorProfile(name="ideal"),
    "paper": SensorProfile(name="paper", **_PAPER),
    "worn": SensorProfile(name="worn", **_PAPER, max_mount_roll_deg=30.0),
    "realistic": SensorProfile(name="realistic", **_REALISTIC),
    "harsh": SensorProfile(name="harsh", **_HARSH),
}


def get_profile(name: str, **overrides) -> SensorProfile:
    """A built-in profile by name, with ``overrides`` (validated);
    ValueError for an unknown name."""
    if name not in PROFILES:
        raise ValueError(f"unknown sensor profile {name!r}; choose from {', '.join(PROFILES)}")
    return PROFILES[name].with_changes(**overrides) if overrides else PROFILES[name]


def load_profile(path: Path) -> SensorProfile:
    """A profile file (YAML or JSON mapping of :class:`SensorProfile` fields, optional ``base``).

    ValueError naming the file and every bad field (unknown, wrong type, out of range)."""
    path = Path(path)
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (OSError, ValueError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read the sensor profile {path}: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(
            f"sensor profile {path}: expected a mapping "
            f"of profile fields, got {type(data).__name__}"
        )
    base = data.pop("base", "ideal")
    if base not in PROFILES:
        raise ValueError(
            f"sensor profile {path}: unknown base {base!r}; choose from {', '.join(PROFILES)}"
        )
    data.setdefault("name", path.stem)
    try:
        return PROFILES[base].with_changes(**data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(map(str, e['loc'])) or 'profile'}: {e['msg']}" for e in exc.errors()
        )
        raise ValueError(f"sensor profile {path}: {problems}") from exc


def resolve_profile(profile: str | SensorProfile, file: Path | None = None) -> SensorProfile:
    """``file`` if given (it wins), else the built-in profile ``profile``."""
    if file is not None:
        return load_profile(file)
    return profile if isinstance(profile, SensorProfile) else get_profile(profile)

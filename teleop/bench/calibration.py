"""``teleop bench calibration``: how well the bands are aligned,
and what heading drift does over time.

Offline, from the pure models (sensor model of ``sim.sensor_model``, arm model,
calibration and re-zero of this package), in simulated time: no processes, no waiting.

1. Calibration accuracy (``trials`` runs). Each band gets the ``paper`` profile's unknown heading
   offset (±30°), noise and quantisation, and a mount roll uniform in ±``mount_roll_deg``. The
   operator hangs the arm for 2 s, then holds it forward for 2 s; with ``pose_sigma_deg`` > 0 the
   poses are held like a person would: each hanging segment off vertical by N(0, σ) about both
   horizontal axes, the forward arm pointing N(0, σ) off straight ahead (both segments), each
   segment N(0, σ) off level and twisted N(0, σ) about its axis. Reported per scenario:

   - heading error: estimated minus true heading offset of each band [deg];
   - mount error: angle between the estimated and the true mount [deg];
   - orientation and wrist error over a traced square (true pose vs eq. (2) of the corrected
     measurements, sensor noise left out to isolate the alignment) [deg, mm], for the two-pose
     calibration and for the one-pose reference calibration (the kinematics' start-up default).

   Figures are the median, 95th percentile and maximum over bands and trials (per trial RMS over
   the path for the path errors).

2. Drift over ``duration_min`` (default 10 min). Each band's heading follows the ``paper``
   profile's drift of 0.5°/min plus its random walk (0.1°/√min); the two bands drift the same way
   or opposite ways (both cases reported). Aligned exactly at t = 0, the operator traces the
   square over and over; the wrist error |p_SW(estimated) - p_SW(true)| is reported over the
   last 30 s before ``duration_min``: never re-zeroed, and re-zeroed every ``rezero_every_min``
   (0.5 s in the reference pose) with the pose exact or held with ``pose_sigma_deg``
   repeatability (heading, elevation, twist each N(0, σ)). Orientation noise is left out here:
   over a 0.5 s window it averages to a few hundredths of a degree.
"""

from __future__ import annotations

import json
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.quaternion import from_rotation, to_rotation
from schemas.messages import Band
from services.kinematics import (
    ArmAlignment,
    BandAlignment,
    ReferencePoseCalibration,
    RezeroWindow,
    estimate_two_pose,
    yaw_quaternion,
)
from sim.arm_ik import arm_orientations
from sim.profile import get_profile
from sim.script import PATH_START_S
from sim.sensor_model import BandImu
from sim.virtual import make_script

RATE_HZ = 50.0
HOLD_S = 2.0
#: Where each pose window starts [s] (hanging, forward), and where the evaluation path starts.
HANG_AT_S, FORWARD_AT_S, PATH_AT_S = 0.0, 3.5, 6.0
#: Sampling of the evaluation path and of the drift simulation [Hz].
PATH_RATE_HZ, DRIFT_RATE_HZ = 10.0, 5.0
REZERO_S = 0.5
LAST_WINDOW_S = 30.0
_HANG = Rotation.from_euler("y", 90, degrees=True)  # the straight segment pointing down


def _stats(values) -> dict[str, float]:
    v = np.abs(np.asarray(values, dtype=float))
    return {
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(np.max(v)),
    }


def _wrap_deg(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def _held_forward(
    rng: np.random.Generator, sigma_deg: float, n_segments: int = 2
) -> list[Rotation]:
    """The reference pose as a person holds it: common heading error,
    per-segment elevation and twist."""
    heading = rng.normal(0.0, sigma_deg)
    return [
        Rotation.from_euler(
            "ZYX", [heading, rng.normal(0.0, sigma_deg), rng.normal(0.0, sigma_deg)], degrees=True
        )
        for _ in range(n_segments)
    ]


def _square_poses(arm: ArmModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True (Q_U, Q_F, p_SW) along the square, from the operator script's start pose to its end."""
    script = make_script(arm, "square")
    t = np.arange(PATH_START_S, script.path_end_s, 1.0 / PATH_RATE_HZ)
    wrist = script.wrist_position(t)
    q_u, q_f = arm_orientations(arm, wrist)
    return q_u, q_f, wrist


def _wrist(arm: ArmModel, r_u: Rotation, r_f: Rotation) -> np.ndarray:
    """Eq. (2), vectorised: p_SW = R_U [l_U 0 0] + R_F [l_F 0 0]."""
    return arm.upper_arm_m * r_u.as_matrix()[:, :, 0] + arm.forearm_m * r_f.as_matrix()[:, :, 0]


def _path_errors(
    arm: ArmModel,
    alignment: ArmAlignment,
    truth: dict[Band, Rotation],
    heading: dict[Band, float],
    mount: dict[Band, Rotation],
    wrist_true: np.ndarray,
) -> tuple[float, float]:
    """RMS orientation error [deg] (both bands) and RMS
    wrist error [mm] of noise-free measurements."""
    corrected, errors = {}, []
    for band in Band:
        measured = Rotation.from_euler("z", heading[band], degrees=True) * truth[band] * mount[band]
        a = alignment.band(band)
        corrected[band] = to_rotation(a.frame) * measured * to_rotation(a.mount).inv()
        errors.append((corrected[band] * truth[band].inv()).magnitude())
    wrist = _wrist(arm, corrected[Band.UPPER], corrected[Band.FOREARM])
    rms_deg = float(np.degrees(np.sqrt(np.mean(np.concatenate(errors) ** 2))))
    rms_mm = float(np.sqrt(np.mean(np.sum((wrist - wrist_true) ** 2, axis=1))) * 1e3)
    return rms_deg, rms_mm


def calibration_accuracy(
    trials: int = 20,
    seed: int = 0,
    pose_sigma_deg: float = 0.0,
    mount_roll_deg: float = 30.0,
    arm: ArmModel | None = None,
) -> dict:
    """Section 1 of the module docstring, one scenario."""
    arm = arm or ArmModel()
    profile = get_profile("paper", max_mount_roll_deg=mount_roll_deg)
    q_u, q_f, wrist_true = _square_poses(arm)
    truth = {Band.UPPER: to_rotation(q_u), Band.FOREARM: to_rotation(q_f)}
    t_hang = HANG_AT_S + np.arange(0.0, HOLD_S, 1.0 / RATE_HZ)
    t_fwd = FORWARD_AT_S + np.arange(0.0, HOLD_S, 1.0 / RATE_HZ)
    out = {
        k: []
        for k in (
            "heading_error_deg",
            "mount_error_deg",
            "two_pose_orientation_deg",
            "two_pose_wrist_mm",
            "one_pose_orientation_deg",
            "one_pose_wrist_mm",
        )
    }
    for trial in range(trials):
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence([seed, trial]).spawn(3)]
        imus = {Band.UPPER: BandImu(profile, rngs[0]), Band.FOREARM: BandImu(profile, rngs[1])}
        forward = _held_forward(rngs[2], pose_sigma_deg)
        windows = {}
        for i, band in enumerate(Band):
            tilt = Rotation.from_rotvec(
                np.radians(np.append(rngs[2].normal(0.0, pose_sigma_deg, 2), 0.0))
            )
            hang = imus[band].measure(t_hang, from_rotation(tilt * _HANG))
            fwd = imus[band].measure(t_fwd, np.tile(from_rotation(forward[i]), (len(t_fwd), 1)))
            windows[band] = (hang, fwd)
        two_pose = estimate_two_pose(
            windows[Band.UPPER][0],
            windows[Band.FOREARM][0],
            windows[Band.UPPER][1],
            windows[Band.FOREARM][1],
        ).alignment
        one_pose = ReferencePoseCalibration(HOLD_S)
        for k in range(len(t_fwd)):
            one_pose.add(
                int(k * 1e9 / RATE_HZ), windows[Band.UPPER][1][k], windows[Band.FOREARM][1][k]
            )
        one_pose.add(int(HOLD_S * 1e9), windows[Band.UPPER][1][-1], windows[Band.FOREARM][1][-1])
        t_mid = FORWARD_AT_S + HOLD_S / 2
        heading = {b: imus[b].yaw_offset_deg + imus[b].drift_rate_deg_per_s * t_mid for b in Band}
        mount = {b: Rotation.from_euler("x", imus[b].mount_roll_deg, degrees=True) for b in Band}
        for band in Band:
            est = two_pose.band(band)
            out["heading_error_deg"].append(
                float(_wrap_deg(est.heading_offset_deg - heading[band]))
            )
            out["mount_error_deg"].append(
                float(np.degrees((to_rotation(est.mount) * mount[band].inv()).magnitude()))
            )
        for name, alignment in (("two_pose", two_pose), ("one_pose", one_pose.result.alignment)):
            deg, mm = _path_errors(arm, alignment, truth, heading, mount, wrist_true)
            out[f"{name}_orientation_deg"].append(deg)
            out[f"{name}_wrist_mm"].append(mm)
    return {
        "trials": trials,
        "pose_sigma_deg": pose_sigma_deg,
        "mount_roll_max_deg": mount_roll_deg,
        **{k: _stats(v) for k, v in out.items()},
    }


def drift_over_time(
    duration_min: float = 10.0,
    rezero_every_min: float = 2.0,
    pose_sigma_deg: float = 2.0,
    trials: int = 10,
    seed: int = 0,
    arm: ArmModel | None = None,
) -> dict:
    """Section 2 of the module docstring: wrist error near the end, per drift case and policy."""
    arm = arm or ArmModel()
    profile = get_profile("paper")
    script = make_script(arm, "square")
    duration_s = duration_min * 60.0
    t = np.arange(0.0, duration_s, 1.0 / DRIFT_RATE_HZ)
    wrist_true = script.wrist_position(PATH_START_S + np.mod(t, script.path.duration_s))
    q_u, q_f = arm_orientations(arm, wrist_true)
    truth = {Band.UPPER: to_rotation(q_u), Band.FOREARM: to_rotation(q_f)}
    rezero_at = np.arange(rezero_every_min * 60.0, duration_s, rezero_every_min * 60.0)
    last = t >= duration_s - LAST_WINDOW_S
    window_t = np.arange(0.0, REZERO_S, 1.0 / RATE_HZ)
    cases = {}
    for case, signs in (("same_direction", (1.0, 1.0)), ("opposite_directions", (1.0, -1.0))):
        results = {"no_rezero": [], "rezero_exact_pose": [], "rezero_held_pose": []}
        final_heading = {k: [] for k in results}
        for trial in range(trials):
            rngs = [
                np.random.default_rng(s) for s in np.random.SeedSequence([seed, trial]).spawn(3)
            ]
            imus = {b: BandImu(profile, rngs[i]) for i, b in enumerate(Band)}
            for sign, band in zip(signs, Band):
                imus[band].drift_rate_deg_per_s = sign * abs(imus[band].drift_rate_deg_per_s)
            # One heading trajectory per band on the union of path and re-zero sample times.
            all_t = np.union1d(t, (rezero_at[:, None] + window_t[None, :]).ravel())
            heading = {b: imus[b].heading_deg(all_t) for b in Band}
            at = {b: (lambda x, h=heading[b], xp=all_t: np.interp(x, xp, h)) for b in Band}
            exact = ArmAlignment(
                *(
                    BandAlignment(yaw_quaternion(-at[b](np.array([0.0]))[0]), (1.0, 0.0, 0.0, 0.0))
                    for b in Band
                )
            )
            for policy in results:
                sigma = pose_sigma_deg if policy == "rezero_held_pose" else 0.0
                rezeros = [] if policy == "no_rezero" else list(rezero_at)
                frames = _frames_over_time(t, exact, rezeros, at, window_t, sigma, rngs[2])
                corrected = {
                    b: Rotation.from_quat(frames[b], scalar_first=True)
                    * Rotation.from_euler("z", at[b](t)[:, None], degrees=True)
                    * truth[b]
                    for b in Band
                }
                wrist = _wrist(arm, corrected[Band.UPPER], corrected[Band.FOREARM])
                error_mm = np.linalg.norm(wrist - wrist_true, axis=1)[last] * 1e3
                results[policy].append(float(np.sqrt(np.mean(error_mm**2))))
                for b in Band:
                    r = Rotation.from_quat(frames[b][-1], scalar_first=True) * Rotation.from_euler(
                        "z", at[b](t[-1:])[:, None], degrees=True
                    )
                    final_heading[policy].append(float(np.degrees(r.magnitude()[0])))
        cases[case] = {
            p: {"wrist_rms_mm": _stats(v), "heading_error_deg": _stats(final_heading[p])}
            for p, v in results.items()
        }
    return {
        "duration_min": duration_min,
        "drift_deg_per_min": profile.yaw_drift_deg_per_min,
        "random_walk_deg_per_sqrt_min": profile.yaw_random_walk_deg_per_sqrt_min,
        "rezero_every_min": rezero_every_min,
        "pose_sigma_deg": pose_sigma_deg,
        "trials": trials,
        "window_s": LAST_WINDOW_S,
        "cases": cases,
    }


def _frames_over_time(
    t, alignment: ArmAlignment, rezero_at, heading_at, window_t, sigma_deg, rng: np.random.Generator
) -> dict[Band, np.ndarray]:
    """F_b (w, x, y, z) in use at each time of ``t``,
    updated by a re-zero at each of ``rezero_at``."""
    frames = {b: np.tile(alignment.band(b).frame, (len(t), 1)) for b in Band}
    for t_k in rezero_at:
        held = _held_forward(rng, sigma_deg)
        window = RezeroWindow(REZERO_S)
        window.start()
        measured = {
            b: from_rotation(
                Rotation.from_euler("z", heading_at[b](t_k + window_t)[:, None], degrees=True)
                * held[i]
            )
            for i, b in enumerate(Band)
        }
        for k, tk in enumerate(window_t):
            window.add(int(tk * 1e9), measured[Band.UPPER][k], measured[Band.FOREARM][k])
        window.add(int(REZERO_S * 1e9), measured[Band.UPPER][-1], measured[Band.FOREARM][-1])
        result = window.estimate(alignment)
        if result.applied:
            alignment = alignment.with_heading_corrections(
                result.delta_upper_deg, result.delta_forearm_deg
            )
        after = t >= t_k + REZERO_S
        for b in Band:
            frames[b][after] = alignment.band(b).frame
    return frames


def _row(stats: dict[str, float], fmt: str = "{:.2f}") -> str:
    return " / ".join(fmt.format(stats[k]) for k in ("median", "p95", "max"))


def calibration(
    trials: Annotated[int, typer.Option(help="Simulated operators per scenario.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed of the simulated operators.")] = 0,
    mount_roll_deg: Annotated[
        float, typer.Option(help="Each band turned about its limb by up to this [deg].")
    ] = 30.0,
    pose_sigma_deg: Annotated[
        float,
        typer.Option(help="How precisely a person holds a pose: std of each pose error [deg]."),
    ] = 2.0,
    duration_min: Annotated[
        float, typer.Option(help="Simulated session length of the drift part [min].")
    ] = 10.0,
    rezero_every_min: Annotated[
        float, typer.Option(help="Re-zero period in the drift part [min].")
    ] = 2.0,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
) -> None:
    """Two-pose band calibration error (vs the one-pose default) and wrist error from heading drift,
    with and without re-zeroing."""
    if trials < 1 or not duration_min > 0 or not rezero_every_min > 0:
        raise typer.BadParameter("trials, duration and re-zero period must be positive")
    report = {
        "calibration": {
            "exact_poses": calibration_accuracy(trials, seed, 0.0, mount_roll_deg),
            "held_poses": calibration_accuracy(trials, seed, pose_sigma_deg, mount_roll_deg),
        },
        "drift": drift_over_time(
            duration_min, rezero_every_min, pose_sigma_deg, max(1, trials // 2), seed
        ),
    }
    if json_out:
        print(json.dumps(report, indent=2))
        return
    console = Console()
    table = Table(
        title=f"Calibration error, bands turned up to ±{mount_roll_deg:g}° on the limb "
        f"({trials} operators; median / p95 / max)"
    )
    table.add_column("")
    for scenario in report["calibration"]:
        table.add_column(
            "exact poses" if scenario == "exact_poses" else f"poses held ±{pose_sigma_deg:g}° (1σ)",
            justify="right",
        )
    rows = [
        ("heading offset error [deg]", "heading_error_deg"),
        ("mount error [deg]", "mount_error_deg"),
        ("two-pose: orientation RMS [deg]", "two_pose_orientation_deg"),
        ("two-pose: wrist RMS [mm]", "two_pose_wrist_mm"),
        ("one-pose: orientation RMS [deg]", "one_pose_orientation_deg"),
        ("one-pose: wrist RMS [mm]", "one_pose_wrist_mm"),
    ]
    for label, key in rows:
        table.add_row(label, *(_row(s[key]) for s in report["calibration"].values()))
    console.print(table)
    drift = report["drift"]
    table = Table(
        title=f"Wrist error over the last {LAST_WINDOW_S:g} s of {duration_min:g} min, drift "
        f"{drift['drift_deg_per_min']:g}°/min + {drift['random_walk_deg_per_sqrt_min']:g}°/√min "
        f"(RMS mm; median / p95 / max of {drift['trials']} runs)"
    )
    table.add_column("bands drift")
    table.add_column("never re-zeroed", justify="right")
    table.add_column(f"re-zero every {rezero_every_min:g} min, exact pose", justify="right")
    table.add_column(f"… pose held ±{pose_sigma_deg:g}°", justify="right")
    for case, policies in drift["cases"].items():
        table.add_row(
            case.replace("_", " "), *(_row(p["wrist_rms_mm"], "{:.1f}") for p in policies.values())
        )
    console.print(table)

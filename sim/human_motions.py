"""Fast, large, human-like arm motions as wrist paths, for the tracking bench's ``human`` family.

The bench's shapes move the wrist at ~0.12 m/s in smooth strokes; a person's arm does not. Each
motion here is a wrist displacement [m] in the shoulder frame Σ_S (x forward, y left, z up; a right
arm) from the virtual operator's start pose (``sim.script.START_BOX_M``, elbow bent),
sampled at 200 Hz and written as a wrist path CSV (``t_s,x_m,y_m,z_m``), which the virtual operator
turns into the two bands' quaternions (its arm model, sensor model and Bluetooth link), so it is
replayed through the kinematics like a recording (``--imu``), with the true wrist known.

- ``wave``: side-to-side oscillation, 1 Hz at ±20 cm, then 2 Hz at ±10 cm (each faded in and out);
- ``bounce``: up-and-down at 1.5 Hz ±15 cm with a forward-back 1 Hz ±8 cm;
- ``abduction``: to the T-pose (arm straight out to the side), sweeps to the front and back twice
  (~0.8 m of wrist travel each way), back to the start;
- ``overhead``: two reaches overhead and back, 0.7 s each way;
- ``reach``: quick reach-and-return strokes (0.35 s out, 0.35 s back) forward, sideways, up-front.

Point-to-point moves follow minimum-jerk profiles (how people reach, Flash & Hogan 1985); peak
wrist speeds are 1.0-2.5 m/s. Times in s, positions in m.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from sim.paths import PATH_HEADER, min_jerk
from sim.script import START_BOX_M

RATE_HZ = 200.0
HOLD_S = 1.0  # still at the start before and after each motion
#: The right arm straight out to the side at shoulder height (T-pose) [m, Σ_S],
#: inside the 0.55 m reach.
T_POSE_M = np.array([0.0, -0.52, 0.0])
FRONT_M = np.array([0.52, 0.0, 0.0])
OVERHEAD_M = np.array([0.15, -0.10, 0.48])


def _moves(
    start: np.ndarray, legs: list[tuple[np.ndarray, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk legs through absolute wrist positions [m, Σ_S], each (point, duration [s]) from
    the last; returns (t, wrist) sampled at RATE_HZ, starting and ending with a HOLD_S hold."""
    t_parts, p_parts, t0, here = [np.arange(0.0, HOLD_S, 1 / RATE_HZ)], [], HOLD_S, start
    p_parts.append(np.tile(start, (len(t_parts[0]), 1)))
    for point, duration in legs:
        t = np.arange(0.0, duration, 1 / RATE_HZ)
        s = min_jerk(t / duration)[:, None]
        t_parts.append(t0 + t)
        p_parts.append(here + s * (point - here))
        t0, here = t0 + duration, point
    t = np.arange(0.0, HOLD_S, 1 / RATE_HZ)
    t_parts.append(t0 + t)
    p_parts.append(np.tile(here, (len(t), 1)))
    return np.concatenate(t_parts), np.vstack(p_parts)


def _oscillation(
    components: list[tuple[np.ndarray, float, float]], cycles: int, fade_s: float = 0.4
):
    """Sum of sinusoids (direction, amplitude [m], frequency [Hz]), ``cycles`` of the slowest, with
    a minimum-jerk fade in and out of the amplitude;
    (t, displacement) with holds before and after."""
    duration = cycles / min(f for _, _, f in components)
    t = np.arange(0.0, duration, 1 / RATE_HZ)
    envelope = min_jerk(t / fade_s) * min_jerk((duration - t) / fade_s)
    d = sum(np.outer(np.sin(2 * np.pi * f * t) * a * envelope, u) for u, a, f in components)
    hold = np.arange(0.0, HOLD_S, 1 / RATE_HZ)
    t_all = np.concatenate([hold, HOLD_S + t, HOLD_S + duration + hold])
    return t_all, np.vstack([np.zeros((len(hold), 3)), d, np.zeros((len(hold), 3))])


def _chain(*parts: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Parts played one after the other (each starts at the time the last ended)."""
    ts, ps, t0 = [], [], 0.0
    for t, p in parts:
        ts.append(t0 + t)
        ps.append(p)
        t0 += t[-1] + 1 / RATE_HZ
    return np.concatenate(ts), np.vstack(ps)


Y, Z, X = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])


def wave() -> tuple[np.ndarray, np.ndarray]:
    return _chain(_oscillation([(Y, 0.20, 1.0)], 3), _oscillation([(Y, 0.10, 2.0)], 4))


def bounce() -> tuple[np.ndarray, np.ndarray]:
    return _oscillation([(Z, 0.15, 1.5), (X, 0.08, 1.0)], 4)


def _sweep(a: np.ndarray, b: np.ndarray, duration: float) -> np.ndarray:
    """Wrist positions along the horizontal arc around the shoulder from ``a`` to ``b`` (same height
    and radius), the angle on one minimum-jerk profile (the arm swung as one), at RATE_HZ."""
    radius = np.linalg.norm(a[:2])
    phi_a, phi_b = np.arctan2(a[1], a[0]), np.arctan2(b[1], b[0])
    phi = phi_a + min_jerk(np.arange(0.0, duration, 1 / RATE_HZ) / duration) * (phi_b - phi_a)
    return np.column_stack([radius * np.cos(phi), radius * np.sin(phi), np.full_like(phi, a[2])])


def abduction() -> tuple[np.ndarray, np.ndarray]:
    start = START_BOX_M
    t_in, to_t_pose = _moves(start, [(T_POSE_M, 1.0)])
    sweeps = np.vstack([_sweep(T_POSE_M, FRONT_M, 1.2), _sweep(FRONT_M, T_POSE_M, 1.2)] * 2)
    t_out, back = _moves(T_POSE_M, [(start, 1.0)])
    return _chain((t_in, to_t_pose), (np.arange(len(sweeps)) / RATE_HZ, sweeps), (t_out, back))


def overhead() -> tuple[np.ndarray, np.ndarray]:
    start = START_BOX_M
    return _moves(start, [(OVERHEAD_M, 0.7), (start, 0.7), (OVERHEAD_M, 0.7), (start, 0.7)])


def reach() -> tuple[np.ndarray, np.ndarray]:
    start = START_BOX_M
    legs = []
    for target in (
        np.array([0.53, 0.0, 0.05]),
        np.array([0.35, -0.30, -0.05]),
        np.array([0.45, 0.10, 0.20]),
    ):
        legs += [(target, 0.35), (target, 0.15), (start, 0.35), (start, 0.4)]
    return _moves(start, legs)


MOTIONS = {
    "wave": wave,
    "bounce": bounce,
    "abduction": abduction,
    "overhead": overhead,
    "reach": reach,
}


def displacement(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], wrist displacement from the start pose (n, 3) [m, Σ_S]) of a motion."""
    t, p = MOTIONS[name]()
    if name in ("abduction", "overhead", "reach"):  # absolute wrist positions
        p = p - START_BOX_M
    return t, p


def write_path_csv(name: str, folder: Path) -> Path:
    """The motion as a wrist path CSV in ``folder`` (created); returns its path."""
    folder.mkdir(parents=True, exist_ok=True)
    t, p = displacement(name)
    out = folder / f"{name}.csv"
    with out.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(PATH_HEADER)
        for ti, pi in zip(t, p):
            writer.writerow([f"{ti:.4f}", *(f"{v:.6f}" for v in pi)])
    return out

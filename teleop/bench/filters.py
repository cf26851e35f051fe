"""Offline comparison of the sync filters under the same simulated sensor conditions.

``python -m teleop.bench.filters`` replays a simulated operator through the real
``Synchroniser`` in virtual time (250 Hz check, 1 kHz control, no network) and scores each 1 kHz
target against the true wrist pose at the same instant (so lag counts as error, as in
teleop.tracking): S_RMSE/S_MAE per axis (paper eq. 18-19), the 3-D RMSE, the orientation RMSE,
the RMS acceleration of the target (smoothness: 50 Hz steps show up here) and the control tick's
cost.

Sensor model (``SensorConditions``), per 50 Hz sample: wrist path = one of the paper's shapes
(min-jerk strokes between the corners, side 0.3 m), forearm orientation = slow pronation and
flexion; measured p_SW = true + white noise + 9 Hz tremor; measured Q_F = true ⊗ small random
rotation; source_ts = sample time + stamping jitter. Transport: latency + gamma jitter, some
packets held 2-3 periods (Bluetooth bunching, delivered in order behind them), some lost.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass
from typing import Annotated

import numpy as np
import typer
from scipy.spatial.transform import Rotation

from common.cli import single_command_app
from common.increments import ArmIncrementValue
from common.quaternion import IDENTITY, conjugate, from_rotation, multiply, to_rotation
from schemas.messages import ArmIncrement, Command, CommandKind, RobotState, RobotStatus
from services.sync import FILTERS, Synchroniser, make_smoother

SHAPES = ("square", "triangle", "circle", "pentagram")
SAMPLE_PERIOD_NS = 20_000_000  # 50 Hz
T0_NS = 1_700_000_000_000_000_000  # virtual epoch of the run
#: Robot pose latched at engage (Σ_MB): in front of the base, gripper pointing down.
P_R0 = np.array([0.45, 0.0, 0.40])
Q_R0 = np.array([0.0, 1.0, 0.0, 0.0])
#: Where the wrist is in Σ_S when the shape starts [m].
P_SW_START = np.array([0.45, 0.0, -0.05])


@dataclass(frozen=True)
class SensorConditions:
    position_noise_m: float = 0.0015  # white noise on p_SW, per axis
    tremor_m: float = 0.0005  # amplitude of 9 Hz physiological tremor
    orientation_noise_deg: float = 0.5  # white noise on Q_F, per axis
    stamp_jitter_ms: float = 1.0  # σ of source_ts around the true sample time
    latency_ms: float = 12.0  # fixed transport delay, sample to sync
    jitter_ms: float = 6.0  # mean of the gamma(2) extra delay
    bunch_probability: float = 0.05  # a packet held 2-3 periods, the next ones queue behind it
    loss_probability: float = 0.02  # a packet never arrives


def wrist_path(
    t_s: np.ndarray, shape: str, side_m: float = 0.3, period_s: float = 6.0
) -> np.ndarray:
    """Wrist displacement [m] (n, 3) drawing ``shape`` in the y-z plane once per period."""
    if shape == "circle":
        phase = 2 * np.pi * t_s / period_s
        return np.stack(
            [np.zeros_like(t_s), side_m / 2 * np.sin(phase), side_m / 2 * (1 - np.cos(phase))], 1
        )
    n, step = {"square": (4, 1), "triangle": (3, 1), "pentagram": (5, 2)}[shape]
    angles = np.pi / 2 + np.arange(n) * step * 2 * np.pi / n
    corners = np.stack([np.zeros(n), side_m / 2 * np.cos(angles), side_m / 2 * np.sin(angles)], 1)
    corners = np.vstack([corners, corners[:1]]) - corners[0]
    stroke_s = period_s / n
    k = (t_s // stroke_s).astype(int) % n
    s = (t_s % stroke_s) / stroke_s
    min_jerk = 10 * s**3 - 15 * s**4 + 6 * s**5
    return corners[k] + (corners[k + 1] - corners[k]) * min_jerk[:, None]


def forearm_path(t_s: np.ndarray, period_s: float = 6.0) -> Rotation:
    """Forearm orientation in Σ_S: ±40° pronation about x, ±15° flexion about y."""
    phase = 2 * np.pi * t_s / period_s
    return Rotation.from_euler(
        "xy", np.stack([40 * np.sin(phase), 15 * np.sin(2 * phase)], 1), degrees=True
    )


@dataclass
class Run:
    """The operator's true motion on the 1 kHz grid and the increments the sync service receives."""

    tick_ns: np.ndarray  # (n,)
    true_p: np.ndarray  # (n, 3) p_SW
    true_q: Rotation  # (n,) Q_F
    deliveries: list[tuple[int, ArmIncrement]]  # (arrival ns, increment), in arrival order


def make_increments(
    p_sw: np.ndarray, q_f: np.ndarray, source_ts_ns, session: str = "bench", first_seq: int = 0
) -> list[ArmIncrement]:
    """One increment chain (eq. 3-4) from absolute poses p_SW (n, 3) [m], Q_F (n, 4), as the
    kinematics service publishes it: seq first_seq.., prev_seq −1 on the first (zero) increment."""
    out = []
    for k in range(len(p_sw)):
        first = k == 0
        value = ArmIncrementValue(
            int(source_ts_ns[k]),
            np.zeros(3) if first else p_sw[k] - p_sw[k - 1],
            IDENTITY if first else multiply(q_f[k], conjugate(q_f[k - 1])),
            p_sw[k],
            q_f[k],
            first,
        )
        out.append(value.message(session, first_seq + k))
    return out


def robot_at_rest(tcp_position_m, tcp_quaternion, t_ns: int) -> RobotState:
    """The RobotState an offline synchroniser starts from: a robot holding its TCP at this pose
    (Σ_MB [m], (w, x, y, z)), not engaged; the synchroniser reads only the pose."""
    return RobotState(
        session="offline",
        seq=0,
        source_ts_ns=t_ns,
        measured_ts_ns=t_ns,
        joint_positions_rad=[0.0],
        ee_position_m=tuple(tcp_position_m),
        ee_quaternion=tuple(tcp_quaternion),
        gripper_width_m=0.0,
        status=RobotStatus.NOT_ENGAGED,
        engaged=False,
    )


def simulate(
    shape: str, conditions: SensorConditions, seed: int, duration_s: float, period_s: float
) -> Run:
    rng = np.random.default_rng(seed)
    c = conditions
    tick_ns = T0_NS + np.arange(0, int(duration_s * 1000)) * 1_000_000
    tick_s = (tick_ns - T0_NS) / 1e9
    sample_ns = T0_NS + np.arange(0, int(duration_s * 1e9), SAMPLE_PERIOD_NS)
    sample_s = (sample_ns - T0_NS) / 1e9
    n = len(sample_ns)
    tremor = c.tremor_m * np.sin(2 * np.pi * 9.0 * sample_s)[:, None] * np.array([0.3, 1.0, 0.6])
    noise_p = rng.normal(0, c.position_noise_m, (n, 3))
    p = P_SW_START + wrist_path(sample_s, shape, period_s=period_s) + noise_p + tremor
    noise = Rotation.from_rotvec(rng.normal(0, np.radians(c.orientation_noise_deg), (n, 3)))
    q = from_rotation(noise * forearm_path(sample_s, period_s))
    arrival = sample_ns + 1e6 * (c.latency_ms + rng.gamma(2.0, c.jitter_ms / 2, n))
    held = rng.random(n) < c.bunch_probability
    arrival[held] += rng.integers(2, 4, held.sum()) * SAMPLE_PERIOD_NS
    arrival = np.maximum.accumulate(arrival).astype(np.int64)  # in-order delivery
    stamp = sample_ns + (1e6 * rng.normal(0, c.stamp_jitter_ms, n)).astype(np.int64)
    lost = rng.random(n) < c.loss_probability
    lost[0] = False
    chain = make_increments(p, q, stamp)
    deliveries = [(int(arrival[k]), chain[k]) for k in range(n) if not lost[k]]
    true_p = P_SW_START + wrist_path(tick_s, shape, period_s=period_s)
    return Run(tick_ns, true_p, forearm_path(tick_s, period_s), deliveries)


def replay(run: Run, filter_name: str, scale: float, engage_s: float) -> dict[str, float]:
    """Drive a Synchroniser through the run in virtual time; score it from the engage on."""
    sync = Synchroniser(make_smoother(filter_name, scale=scale))
    sync.set_robot_state(robot_at_rest(P_R0, Q_R0, T0_NS))
    engage_ns = T0_NS + int(engage_s * 1e9)
    n = len(run.tick_ns)
    p_out, q_out = np.zeros((n, 3)), np.zeros((n, 4))
    engaged = np.zeros(n, dtype=bool)
    cost_ns = np.zeros(n, dtype=np.int64)
    next_delivery = 0
    commanded = False
    for i, now in enumerate(run.tick_ns.tolist()):
        while next_delivery < len(run.deliveries) and run.deliveries[next_delivery][0] <= now:
            sync.push_increment(run.deliveries[next_delivery][1], run.deliveries[next_delivery][0])
            next_delivery += 1
        if not commanded and now >= engage_ns:
            sync.push_command(
                Command(session="bench", seq=0, source_ts_ns=now, kind=CommandKind.ENGAGE), now
            )
            commanded = True
        if i % 4 == 0:  # the 250 Hz check loop
            sync.check()
        t0 = time.perf_counter_ns()
        target = sync.control(now)
        cost_ns[i] = time.perf_counter_ns() - t0
        p_out[i], q_out[i], engaged[i] = target.position_m, target.quaternion, target.engaged
    first = int(np.argmax(engaged))
    keep = slice(first, n)
    human = P_R0 + scale * (run.true_p[keep] - run.true_p[first])
    error = human - p_out[keep]
    true_r = run.true_q[keep] * run.true_q[first].inv() * to_rotation(Q_R0)
    angle = (true_r.inv() * to_rotation(q_out[keep])).magnitude()
    accel = np.linalg.norm(np.diff(p_out[keep], 2, axis=0), axis=1) / 1e-6
    out = {f"rmse_{a}_m": float(v) for a, v in zip("xyz", np.sqrt(np.mean(error**2, axis=0)))}
    out.update({f"mae_{a}_m": float(v) for a, v in zip("xyz", np.mean(np.abs(error), axis=0))})
    out["rmse_3d_m"] = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
    out["rmse_orientation_deg"] = float(np.degrees(np.sqrt(np.mean(angle**2))))
    out["accel_rms_m_s2"] = float(np.sqrt(np.mean(accel**2)))
    out["tick_p50_us"], out["tick_p99_us"] = (
        float(v) / 1e3 for v in np.percentile(cost_ns, [50, 99])
    )
    return out


def benchmark(
    shape: Annotated[str, typer.Option(help=f"{', '.join(SHAPES)} or all.")] = "all",
    seeds: Annotated[int, typer.Option(help="Runs per shape (different noise).")] = 3,
    duration: Annotated[float, typer.Option(help="Length of each run [s].")] = 12.0,
    period: Annotated[
        float, typer.Option(help="Time to draw the shape once [s] (smaller: faster).")
    ] = 6.0,
    scale: Annotated[float, typer.Option(help="Mapping scale human -> robot.")] = 1.0,
    loss: Annotated[
        float, typer.Option(help="Packet loss probability.")
    ] = SensorConditions.loss_probability,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table.")
    ] = False,
) -> None:
    """Score the paper and best filters on the same simulated runs (see the module docstring)."""
    logging.getLogger("sync").setLevel(logging.ERROR)  # the simulated losses are expected
    shapes = SHAPES if shape == "all" else (shape,)
    if not set(shapes) <= set(SHAPES):
        raise typer.BadParameter(f"unknown shape {shape!r}", param_hint="--shape")
    conditions = SensorConditions(loss_probability=loss)
    results: dict[str, dict[str, dict[str, float]]] = {}
    for name in shapes:
        runs = [simulate(name, conditions, seed, duration, period) for seed in range(seeds)]
        results[name] = {}
        for f in FILTERS:
            scores = [replay(run, f, scale, engage_s=1.0) for run in runs]
            results[name][f] = {k: float(np.mean([s[k] for s in scores])) for k in scores[0]}
    if json_out:
        print(
            json.dumps(
                {"conditions": asdict(conditions), "period_s": period, "results": results}, indent=2
            )
        )
        return
    cols = ("rmse_x_m", "rmse_y_m", "rmse_z_m", "mae_x_m", "mae_y_m", "mae_z_m", "rmse_3d_m")
    print(
        f"{'shape':10} {'filter':6} "
        + " ".join(f"{c[:-2]:>9}" for c in cols)
        + f" {'ori_deg':>8} {'acc_m/s2':>9} {'tick_us p50/p99':>16}"
    )
    for name, by_filter in results.items():
        for f, r in by_filter.items():
            print(
                f"{name:10} {f:6} "
                + " ".join(f"{r[c] * 1000:9.2f}" for c in cols)
                + f" {r['rmse_orientation_deg']:8.2f} {r['accel_rms_m_s2']:9.0f}"
                + f" {r['tick_p50_us']:7.1f}/{r['tick_p99_us']:<7.1f}"
            )
    print("(positions in mm; errors against the true wrist pose at the same instant)")


if __name__ == "__main__":
    single_command_app(benchmark)()

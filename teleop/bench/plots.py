"""Pictures of bench runs (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402

from teleop.tracking import AXES, TrackingResult  # noqa: E402


def plot_tracking(result: TrackingResult, title: str, path: Path) -> Path:
    """T_H and T_R overlaid in the frontal (y-z) plane and per axis over time,
    like the paper's Fig. 4."""
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(
        result.human_m[:, 1] * 1e3, result.human_m[:, 2] * 1e3, label="T_H operator wrist", lw=1.5
    )
    ax.plot(
        result.robot_m[:, 1] * 1e3,
        result.robot_m[:, 2] * 1e3,
        label="T_R robot TCP",
        lw=1.0,
        ls="--",
    )
    ax.set_xlabel("Y [mm]")
    ax.set_ylabel("Z [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title)
    metrics = result.metrics()
    for i, axis in enumerate(AXES):
        a = fig.add_subplot(3, 2, 2 * (i + 1))
        a.plot(result.t_s, result.human_m[:, i] * 1e3, lw=1.2, label="T_H")
        a.plot(result.t_s, result.robot_m[:, i] * 1e3, lw=1.0, ls="--", label="T_R")
        m = metrics[axis]
        a.set_ylabel(f"{axis.upper()} [mm]")
        a.set_title(
            f"S_RMSE {m['rmse_m'] * 1e3:.2f} mm, S_MAE {m['mae_m'] * 1e3:.2f} mm", fontsize=9
        )
        a.grid(True, alpha=0.3)
        if i == 2:
            a.set_xlabel("time since engage [s]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_latency(
    hops_ms: dict[str, np.ndarray],
    loop_seconds: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    title: str,
    path: Path,
    e2e_goal_ms: float,
    jitter_goal_us: float,
    judged_s: tuple[float, float] | None = None,
) -> Path:
    """Left: the distribution (CDF) of each hop's and the end-to-end latency [ms]. Right: each 1 kHz
    loop's period jitter p99 second by second [µs] (``loop_seconds``: name -> (seconds since the
    first report, jitter p99 [µs], overruns, judged) per second), so a host's bad seconds show as
    the same spikes in every loop, the bare reference loop's too. The legend's figures are those of
    the judged seconds (what the bench reports), ``judged_s`` (same time axis) is shaded."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    for name, ms in hops_ms.items():
        if ms.size:
            x = np.sort(ms)
            left.step(
                x,
                np.arange(1, x.size + 1) / x.size,
                where="post",
                lw=2.0 if name == "e2e" else 1.0,
                label=f"{name} (p99 {np.percentile(ms, 99):.2f} ms)",
            )
    left.axvline(e2e_goal_ms, color="k", ls=":", lw=1, label=f"e2e goal: p99 <= {e2e_goal_ms:g} ms")
    left.axhline(0.99, color="grey", ls=":", lw=0.8)
    left.set_xscale("log")
    left.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    left.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    left.xaxis.set_minor_formatter(NullFormatter())
    left.set_xlabel("latency [ms]")
    left.set_ylabel("share of samples at or below")
    left.grid(True, which="both", alpha=0.3)
    left.legend(fontsize=8, loc="lower right")
    left.set_title(title, fontsize=10)
    for name, (t_s, jitter, overruns, judged) in loop_seconds.items():
        if len(t_s):
            figures = (
                f"worst {jitter[judged].max():.0f} µs, {int(overruns[judged].sum())} overruns"
                if judged.any()
                else "no judged second"
            )
            right.plot(t_s, jitter, marker=".", lw=1.0, label=f"{name} ({figures})")
    right.axhline(
        jitter_goal_us, color="k", ls=":", lw=1, label=f"goal: p99 <= {jitter_goal_us:g} µs"
    )
    if judged_s is not None:
        right.axvspan(
            *judged_s, color="0.9", zorder=0, label="judged: the robot follows the operator"
        )
    right.set_yscale("log")
    right.set_xlabel("time [s]")
    right.set_ylabel("period jitter p99 in that second [µs]")
    right.grid(True, which="both", alpha=0.3)
    right.legend(fontsize=8, loc="best")
    right.set_title("1 kHz loops, second by second", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

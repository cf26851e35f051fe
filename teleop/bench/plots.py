"""Pictures of tracking runs (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from teleop.tracking import AXES, TrackingResult  # noqa: E402


def plot_tracking(result: TrackingResult, title: str, path: Path) -> Path:
    """T_H and T_R overlaid in the frontal (y-z) plane and per axis over time, like the paper's Fig. 4."""
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(result.human_m[:, 1] * 1e3, result.human_m[:, 2] * 1e3, label="T_H operator wrist", lw=1.5)
    ax.plot(result.robot_m[:, 1] * 1e3, result.robot_m[:, 2] * 1e3, label="T_R robot TCP", lw=1.0, ls="--")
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
        a.set_title(f"S_RMSE {m['rmse_m'] * 1e3:.2f} mm, S_MAE {m['mae_m'] * 1e3:.2f} mm", fontsize=9)
        a.grid(True, alpha=0.3)
        if i == 2:
            a.set_xlabel("time since engage [s]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

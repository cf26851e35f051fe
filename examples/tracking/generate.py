"""Write the tracking bench's inputs that are not among the paper's four shapes.

    python -m examples.tracking.generate            # rewrites the files next to this script

- ``reach_path.csv`` (``teleop bench tracking --path``): the wrist of someone moving objects about
  on a table: three reaches with depth, sideways and height components (0.17-0.32 m), each a
  minimum-jerk move of 1.2-1.6 s with a pause between, and back to the start. Unlike the shapes,
  the motion changes depth (x) by up to 0.18 m and every segment starts and ends at rest.
- ``reach_imu.csv`` (``teleop bench tracking --imu``): a recording of the two bands' quaternions,
  as the virtual operator with the ``paper`` sensor profile (noise, drift, quantisation, mount;
  seed 7) measures them while following ``reach_path.csv``, sampled at 50 Hz for the whole
  script (calibration, move to the start, engage at 6 s, the path, a hold). The bench replays it
  and compares the robot with the wrist path these quaternions give by eq. (2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.arm_model import ArmModel
from schemas.messages import Band
from services.ingest.devices.csv_replay import HEADER as IMU_HEADER
from sim.paths import PATH_HEADER, min_jerk
from sim.virtual import VirtualOperator, make_script

HERE = Path(__file__).parent
#: (target displacement from the start [m], move duration [s], pause after it [s]).
REACHES = [
    ((0.08, 0.15, 0.05), 1.4, 0.6),
    ((0.06, -0.15, 0.15), 1.6, 0.6),
    ((-0.12, 0.05, 0.20), 1.2, 0.6),
    ((0.0, 0.0, 0.0), 1.6, 0.5),
]
PATH_RATE_HZ = 100.0
IMU_RATE_HZ = 50.0
RECORDING_S = 20.0
RECORDING_SEED = 7


def reach_path() -> np.ndarray:
    """(n, 4) rows t_s, x_m, y_m, z_m of the reaching path."""
    t_end = sum(move + pause for _, move, pause in REACHES)
    t = np.arange(0.0, t_end + 1e-9, 1.0 / PATH_RATE_HZ)
    p = np.zeros((len(t), 3))
    start, t0 = np.zeros(3), 0.0
    for target, move, pause in REACHES:
        target = np.asarray(target)
        s = min_jerk((t - t0) / move)[:, None]
        inside = t >= t0
        p[inside] = (start + s * (target - start))[inside]
        start, t0 = target, t0 + move + pause
    return np.column_stack([t, p])


def band_recording(path_csv: Path) -> np.ndarray:
    """(n, 9) rows t_s, Q_U (w, x, y, z), Q_F (w, x, y, z) as the bands measure them."""
    operator = VirtualOperator(make_script(ArmModel(), path_csv=path_csv), "paper", RECORDING_SEED)
    t = np.arange(0.0, RECORDING_S, 1.0 / IMU_RATE_HZ)
    _, q_u, q_f = operator.true_pose(t)
    measured_u = operator.imus[Band.UPPER].measure(t, q_u)
    measured_f = operator.imus[Band.FOREARM].measure(t, q_f)
    return np.column_stack([t, measured_u, measured_f])


def main() -> None:
    path_csv = HERE / "reach_path.csv"
    np.savetxt(
        path_csv, reach_path(), fmt="%.6f", delimiter=",", header=",".join(PATH_HEADER), comments=""
    )
    np.savetxt(
        HERE / "reach_imu.csv",
        band_recording(path_csv),
        fmt="%.8f",
        delimiter=",",
        header=",".join(IMU_HEADER),
        comments="",
    )
    print(f"wrote {path_csv} and {HERE / 'reach_imu.csv'}")


if __name__ == "__main__":
    main()

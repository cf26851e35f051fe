"""`teleop emg evaluate --plot` as a process: one picture per real session, written where asked."""

import subprocess
import sys
from pathlib import Path

from tests.emg_data import session_dir

TELEOP = str(Path(sys.executable).with_name("teleop"))


def test_evaluate_writes_one_picture_per_session(tmp_path):
    model = tmp_path / "m.skops"
    train = subprocess.run(
        [
            TELEOP,
            "emg",
            "train",
            "--data",
            str(session_dir("10000-1")),
            "--out",
            str(model),
            "--detector",
            "robust",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert train.returncode == 0, train.stderr
    result = subprocess.run(
        [
            TELEOP,
            "emg",
            "evaluate",
            "--model",
            str(model),
            "--data",
            str(session_dir("10000-2")),
            str(session_dir("10000-3")),
            "--plot",
            str(tmp_path / "plots"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "emg_10000-2.png",
        "emg_10000-3.png",
    ]

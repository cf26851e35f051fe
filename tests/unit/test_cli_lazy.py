"""`teleop` imports a command's module only when that command is used, and still lists them all."""

import subprocess
import sys

from typer.testing import CliRunner

from teleop.cli import app

BENCHES = ("tracking", "latency", "tasks", "faults", "calibration")


def test_importing_the_cli_leaves_the_benchmarks_and_plotting_unimported():
    probe = (
        "import sys, teleop.cli; "
        "print(sorted(m for m in ('matplotlib', 'teleop.bench.tracking', 'teleop.bench.tasks', "
        "'teleop.emg.cli') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def test_help_lists_every_lazy_command_with_its_help():
    result = CliRunner().invoke(app, ["bench", "--help"])
    assert result.exit_code == 0, result.output
    for name in BENCHES:
        assert name in result.output
    assert "S_RMSE" in result.output  # the tracking bench's own docstring, so it was loaded
    top = CliRunner().invoke(app, ["--help"])
    for name in (
        "emg",
        "calibrate",
        "rezero",
        "lsl-outlet",
        "up",
        "replay",
        "status",
        "estop",
        "reset",
        "engage",
        "disengage",
        "release",
    ):
        assert name in top.output


def test_a_lazy_command_parses_its_options_and_rejects_unknown_ones():
    ok = CliRunner().invoke(app, ["emg", "train", "--help"])
    assert ok.exit_code == 0 and "--calibration-fraction" in ok.output
    bad = CliRunner().invoke(app, ["bench", "tracking", "--no-such-option"])
    assert bad.exit_code == 2 and "No such option" in bad.output
    unknown = CliRunner().invoke(app, ["bench", "nosuch"])
    assert unknown.exit_code == 2 and "No such command" in unknown.output

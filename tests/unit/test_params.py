"""Every service's parameter model: defaults, files, errors, flags over files,
and `teleop params`."""

import json

import pytest
import typer
import yaml
from typer.testing import CliRunner

from common.cli import single_command_app
from common.params import load_params, rows, to_yaml
from services.emg.params import EmgParams
from services.ingest.params import IngestParams
from services.kinematics.params import KinematicsParams
from services.sync.filters.best import BestParams
from services.sync.params import SyncParams
from services.viewer.params import ViewerParams
from teleop.cli import app

MODELS = [SyncParams, KinematicsParams, EmgParams, IngestParams, ViewerParams]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_every_field_has_a_default_and_a_description(model):
    params = model()
    listed = list(rows(params))
    assert listed and all(r.description for r in listed), [
        r.name for r in listed if not r.description
    ]
    assert all(r.value == r.default for r in listed)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_yaml_and_json_files_round_trip(model, tmp_path):
    params = model()
    (tmp_path / "p.yaml").write_text(to_yaml(params))
    (tmp_path / "p.json").write_text(params.model_dump_json())
    assert model.from_file(tmp_path / "p.yaml") == params
    assert model.from_file(tmp_path / "p.json") == params


def test_the_sync_defaults_are_the_filters_own():
    p = SyncParams()
    assert (p.filter, p.scale, p.window) == ("best", 1.0, 10)
    assert p.best.to() == BestParams()
    assert {r.name: r.unit for r in rows(p)}["best.initial_acceleration_m_s2"] == "m/s²"
    sync = SyncParams(filter="paper", window=4, grip_timeout_s=0.2).synchroniser()
    assert sync.smoother.window == 4 and sync.grip._timeout_ns == 200_000_000


def test_a_file_sets_a_nested_filter_parameter(tmp_path):
    (tmp_path / "p.yaml").write_text("scale: 0.5\nbest:\n  robot_lead_s: 0.0\n")
    p = load_params(SyncParams, tmp_path / "p.yaml")
    assert p.scale == 0.5 and p.best.robot_lead_s == 0.0 and p.best.to().robot_lead_s == 0.0
    assert p.smoother().params.robot_lead_s == 0.0


@pytest.mark.parametrize(
    "text, says",
    [
        ("windw: 4\n", "unknown field 'windw' (did you mean window?)"),
        (
            "best:\n  robot_lead: 0.01\n",
            "unknown field 'best.robot_lead' (did you mean robot_lead_s?)",
        ),
        ("window: 0\n", "window: Input should be greater than or equal to 1 (got 0)"),
        (
            "best:\n  position_noise_m: -1\n",
            "best.position_noise_m: Input should be greater than 0 (got -1)",
        ),
        ("scale: .nan\n", "scale: Input should be a finite number"),
        ("filter: kalman\n", "filter: Input should be 'paper' or 'best' (got 'kalman')"),
        ("- 1\n- 2\n", "Input should be a valid dictionary"),
        ("scale: [1\n", "cannot read it"),
    ],
)
def test_a_bad_file_is_a_usage_error_that_says_what_is_wrong(tmp_path, text, says):
    (tmp_path / "p.yaml").write_text(text)
    with pytest.raises(typer.BadParameter) as info:
        load_params(SyncParams, tmp_path / "p.yaml")
    assert says in info.value.message


def test_a_missing_file_is_a_usage_error(tmp_path):
    with pytest.raises(typer.BadParameter, match="cannot read it"):
        load_params(KinematicsParams, tmp_path / "nope.yaml")


def test_a_flag_overrides_the_file_and_is_checked_like_it(tmp_path):
    (tmp_path / "k.json").write_text(json.dumps({"upper_arm_m": 0.32, "forearm_m": 0.27}))
    p = load_params(KinematicsParams, tmp_path / "k.json", forearm_m=0.24, rezero_s=None)
    assert (p.upper_arm_m, p.forearm_m, p.rezero_s) == (0.32, 0.24, 0.5)
    with pytest.raises(typer.BadParameter) as info:
        load_params(KinematicsParams, tmp_path / "k.json", forearm_m=25.0)  # centimetres
    assert info.value.param_hint == "--forearm-m" and "less than 1" in info.value.message
    with pytest.raises(typer.BadParameter) as info:
        load_params(EmgParams, None, {"sample_rate_hz": "--sample-rate"}, sample_rate_hz=-1.0)
    assert info.value.param_hint == "--sample-rate"


def test_a_service_refuses_a_bad_params_file_without_a_traceback(tmp_path):
    from services.sync.node import main

    (tmp_path / "p.yaml").write_text("windw: 4\n")
    result = CliRunner().invoke(single_command_app(main), ["--params", str(tmp_path / "p.yaml")])
    assert result.exit_code == 2, result.output
    assert (
        "unknown field 'windw' (did you mean window?)" in result.output
        and "Traceback" not in result.output
    )


def test_teleop_params_prints_a_table_and_files_to_pass_back(tmp_path):
    runner = CliRunner()
    table = runner.invoke(app, ["params", "kinematics"], env={"COLUMNS": "200"})
    assert table.exit_code == 0, table.output
    for cell in (
        "upper_arm_m",
        "0.3",
        "m",
        "upper arm length l_U, shoulder to elbow [m]",
        "rezero_s",
    ):
        assert cell in table.output
    written = runner.invoke(app, ["params", "sync", "--yaml"])
    assert written.exit_code == 0, written.output
    assert (
        "# sliding-average window N of the paper filter [increments]\nwindow: 10\n"
        in written.output
    )
    edited = yaml.safe_load(written.output) | {"window": 5}
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(edited))
    assert SyncParams.from_file(tmp_path / "mine.yaml") == SyncParams(window=5)
    shown = runner.invoke(
        app, ["params", "sync", "--params", str(tmp_path / "mine.yaml")], env={"COLUMNS": "200"}
    )
    assert shown.exit_code == 0 and "value" in shown.output
    as_json = runner.invoke(app, ["params", "emg", "--json"])
    assert json.loads(as_json.output) == EmgParams().model_dump(mode="json")
    unknown = runner.invoke(app, ["params", "gripper"])
    assert unknown.exit_code == 2 and "unknown service 'gripper'" in unknown.output

"""``teleop bench tasks``' Table II: mean ± sd over successes, failures by kind,
both filters, --from-trials."""

from __future__ import annotations

import json
from dataclasses import asdict

from rich.console import Console
from typer.testing import CliRunner

from teleop.bench.tasks import TrialResult, results_table, summarise_filters


def _trial(
    seed, success, time_s=None, failure=None, filter="best", task="handover", interface="armband"
):
    return TrialResult(
        task, interface, seed, success, time_s, "x", 0.5, 1.0, filter=filter, failure=failure
    )


def _trials():
    return [
        _trial(0, True, 10.0),
        _trial(1, True, 14.0),
        _trial(2, False, failure="missed_grasp"),
        _trial(3, False, failure="timeout"),
        _trial(0, True, 20.0, filter="paper"),
        _trial(1, False, failure="drop", filter="paper"),
        _trial(0, True, 12.0, interface="haptic"),
    ]


def test_the_summary_has_mean_and_sd_of_the_successes_and_failures_by_kind():
    summary = summarise_filters(_trials())
    best = summary["tasks"]["handover"]["armband"]
    assert summary["filter"] == "best"
    assert best["success_rate"] == 0.5 and best["trials"] == 4
    assert best["mean_time_s"] == 12.0 and abs(best["time_sd_s"] - 2.8284) < 1e-3
    assert best["failures"] == {"missed_grasp": 1, "timeout": 1}
    paper = summary["by_filter"]["paper"]["tasks"]["handover"]["armband"]
    assert paper["failures"] == {"drop": 1} and paper["time_sd_s"] is None  # one success: no sd
    assert summary["tasks"]["handover"]["haptic"]["success_rate"] == 1.0


def test_the_table_shows_both_filters_and_the_papers_table_ii():
    console = Console(record=True, width=200)
    console.print(results_table(summarise_filters(_trials()), "t"))
    text = console.export_text()
    assert "12.0 ± 2.8" in text and "filter paper" in text and "filter best" in text
    assert "missed_grasp 1" in text and "16.6" in text  # the paper's armband handover time


def test_from_trials_prints_the_json_of_a_trials_file(tmp_path):
    from teleop.cli import app

    path = tmp_path / "trials.jsonl"
    path.write_text("".join(json.dumps(asdict(t)) + "\n" for t in _trials()))
    result = CliRunner().invoke(app, ["bench", "tasks", "--from-trials", str(path), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["by_filter"]["best"]["tasks"]["handover"]["armband"]["failures"]["timeout"] == 1

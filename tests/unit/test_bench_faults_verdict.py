"""The fault bench's verdicts: a scenario passes only if it has cases and every case passed."""

from __future__ import annotations

from teleop.bench.faults import _all_passed, _passed


def test_a_scenario_with_its_own_verdict_is_that_verdict():
    assert _passed({"pass": True, "payloads": 3})
    assert not _passed({"pass": False})


def test_a_scenario_of_cases_passes_only_if_every_case_does():
    assert _passed({"sync": {"pass": True}, "robot": {"pass": True}})
    assert not _passed({"sync": {"pass": True}, "robot": {"pass": False}})


def test_no_cases_is_no_pass():
    assert not _passed({})
    assert not _all_passed({})
    assert not _all_passed({"kill": {}})
    assert _all_passed({"kill": {"sync": {"pass": True}}, "router": {"pass": True}})

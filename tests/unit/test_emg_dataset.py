"""The Myo recordings loader: every way the study's files were written loads; malformed lines are
reported once per file and skipped, not shifted; an unusable session is skipped by the bench."""

import json
import logging

import numpy as np
import pytest
from typer.testing import CliRunner

from common.myo_readings import NotASessionError, find_sessions, load_file, load_session
from teleop.emg.cli import emg_app
from tests.emg_data import myo_root, session_dir

GOOD = "1,2,3,4,5,6,7,8,0"


def write_session(folder, rest_lines, fist_lines):
    folder.mkdir(parents=True)
    (folder / "0.txt").write_text("\n".join(rest_lines) + "\n")
    (folder / "7.txt").write_text(
        "\r\n".join(fist_lines)
    )  # CRLF and no final newline, as in the data
    return folder


def test_malformed_lines_are_reported_and_skipped(tmp_path):
    lines = [
        GOOD,
        "6,2-2,1,-2,-2,4,4,-3,-7,7",  # 10 fields (the known defect of 64917-3)
        ",-5,-5,-11,7,-2,55,5,7",  # empty field
        "1,2,3,4,5,6,7,200,7",  # outside int8
        "1,2,3,4,5,6,7,8,3",  # a label that does not belong in this file
        "-1,-2,-3,-4,-5,-6,-7,-8,7",
        "",
    ]
    path = tmp_path / "7.txt"
    path.write_text("\n".join(lines))
    segment, bad = load_file(path)
    assert [(m.line, m.reason) for m in bad] == [
        (2, "10 fields, expected 9"),
        (3, "non-integer field"),
        (4, "sample outside [-128, 127]"),
        (5, "unexpected label 3"),
    ]
    np.testing.assert_array_equal(
        segment.emg, [[1, 2, 3, 4, 5, 6, 7, 8], [-1, -2, -3, -4, -5, -6, -7, -8]]
    )
    np.testing.assert_array_equal(segment.grip, [False, True])
    assert "7.txt:2: 10 fields" in str(bad[0])


def test_session_folder_and_clear_errors(tmp_path):
    folder = write_session(
        tmp_path / "right_hand" / "123-2", [GOOD] * 10, [GOOD] * 5 + [GOOD[:-1] + "7"] * 5
    )
    session = load_session(folder)
    assert (session.participant, session.session, session.name) == ("123", "2", "123-2")
    assert [len(s) for s in session.segments] == [10, 10]
    assert session.segments[1].grip.sum() == 5
    # Samples since the last label change, for the settle rule of the scoring.
    np.testing.assert_array_equal(session.segments[1].since_change[4:7], [10**9 + 4, 0, 1])
    head, tail = session.split(0.4)
    assert [len(s) for s in head] == [4, 4] and [len(s) for s in tail] == [6, 6]
    assert tail[1].since_change[1] == 0  # the split keeps the count from the whole file
    assert find_sessions(tmp_path) == [folder]

    (tmp_path / "empty").mkdir()
    with pytest.raises(NotASessionError, match=r"not a session folder: missing 0.txt, 7.txt"):
        load_session(tmp_path / "empty")
    with pytest.raises(NotASessionError, match="is not a directory"):
        load_session(tmp_path / "nope")
    with pytest.raises(NotASessionError, match="no session folders"):
        find_sessions(tmp_path / "empty")


def test_real_defect_in_shared_data_is_skipped():
    session = load_session(session_dir("64917-3"))
    assert [m.line for m in session.malformed] == [1347, 1348]
    assert session.malformed[0].reason == "10 fields, expected 9"
    fist = session.segments[1]
    assert fist.emg.shape[1] == 8 and np.all(np.abs(fist.emg) <= 128)
    assert len(find_sessions(myo_root())) >= 59


def test_blanks_around_separators_and_crlf(tmp_path):
    path = tmp_path / "7.txt"
    path.write_bytes(
        b"1, 2, 3, 4, 5, 6, 7, 8, 0\r\n-1 ,-2,\t-3, "
        b"-4, -5, -6, -7, -8, 7\r\n  9,9,9,9,9,9,9,9,7  \r\n"
    )
    segment, bad = load_file(path)
    assert bad == []
    np.testing.assert_array_equal(
        segment.emg[:2], [[1, 2, 3, 4, 5, 6, 7, 8], [-1, -2, -3, -4, -5, -6, -7, -8]]
    )
    np.testing.assert_array_equal(segment.grip, [False, True, True])
    path.write_bytes(
        b"\xef\xbb\xbf1,2,3,4,5,6,7,8,0\n1,2,3,4,5,6,7,8,0"
    )  # a byte-order mark, LF, no final newline
    assert len(load_file(path)[0]) == 2
    path.write_text("1 2,3,4,5,6,7,8,9,0\n")  # a blank inside a number is no separator
    segment, bad = load_file(path)
    assert len(segment) == 0 and [(m.line, m.reason) for m in bad] == [(1, "non-integer field")]


def test_a_malformed_line_is_reported_once_per_file(tmp_path, caplog):
    path = tmp_path / "7.txt"
    path.write_text("\n".join([GOOD] * 5 + ["1,2,3"] * 4000 + [GOOD]))
    with caplog.at_level(logging.WARNING, logger="common.myo_readings"):
        segment, bad = load_file(path)
    assert len(segment) == 6 and len(bad) == 4000
    assert len(caplog.records) == 1
    message = caplog.records[0].getMessage()
    assert "skipped 4000 malformed lines" in message and "7.txt:6: 3 fields" in message


def real_as_written_elsewhere(source, folder):
    """A real session rewritten as other participants of the study wrote theirs: ', ' and CRLF."""
    folder.mkdir(parents=True)
    for name in ("0.txt", "7.txt"):
        lines = (source / name).read_text().splitlines()
        (folder / name).write_bytes("\r\n".join(line.replace(",", ", ") for line in lines).encode())


def test_bench_skips_a_session_with_nothing_valid_and_finishes(tmp_path):
    root = tmp_path / "readings" / "right_hand"
    for i in (
        1,
        2,
    ):  # a participant named otherwise than the shared ones: an evaluation participant
        real_as_written_elsewhere(session_dir(f"10000-{i}"), root / f"anna.k-{i}")
    broken = root / "anna.k-3"
    broken.mkdir()
    (broken / "0.txt").write_text("rest\n" * 50)
    (broken / "7.txt").write_text("")
    result = CliRunner().invoke(
        emg_app, ["bench", "--data", str(tmp_path / "readings"), "--detector", "robust", "--json"]
    )
    assert result.exit_code == 0, result.output
    runs = {r["protocol"]: r for r in json.loads(result.stdout)}
    assert set(runs) == {"within-session", "cross-session", "recalibrated"}
    for run in runs.values():
        reasons = {s["session"]: s["reason"] for s in run["skipped"]}
        assert "no valid samples (50 malformed lines" in reasons["anna.k-3"]
        assert run["by_split"]["development"]["tested"] == 0
    assert (
        runs["within-session"]["tested"] == 2
        and runs["within-session"]["median_balanced_accuracy"] > 0.9
    )
    assert runs["cross-session"]["tested"] == 1 and runs["recalibrated"]["tested"] == 1
    assert [s["session"] for s in runs["cross-session"]["sessions"]] == ["anna.k-2"]
    assert runs["cross-session"]["sessions"][0]["split"] == "evaluation"


def test_bench_on_the_development_participants_only(tmp_path):
    root = tmp_path / "readings" / "right_hand"
    real_as_written_elsewhere(session_dir("10000-1"), root / "10000-1")  # a development one
    real_as_written_elsewhere(session_dir("10000-2"), root / "anna.k-1")  # an evaluation one
    result = CliRunner().invoke(
        emg_app,
        [
            "bench",
            "--data",
            str(tmp_path / "readings"),
            "--split",
            "development",
            "--protocol",
            "within-session",
            "--detector",
            "steady",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    run = json.loads(result.stdout)
    assert run["split"] == "development" and run["tested"] == 1
    assert [s["session"] for s in run["sessions"]] == ["10000-1"]
    assert run["by_split"]["evaluation"]["tested"] == 0

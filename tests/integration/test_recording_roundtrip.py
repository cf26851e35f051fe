"""`teleop record` a live run, `teleop replay --compare` it into a fresh robot: the same robot
path within 1 mm.

One router, two sessions, the real processes (real MuJoCo). First ``live``: a robot, a sync
(filter best), the kinematics and the virtual operator (profile ideal, a 10 cm minimum-jerk
line), recorded by `teleop record` (the operator waits for it: ``--wait-for ...,recorder``).
When the operator's script has ended, the recorder and the live services stop, and a fresh
robot starts in ``again`` (one stack at a time: two 1 kHz robots and syncs next to the operator
overloaded this 2-core host).

**Robot alone** (the test that must pass): `teleop replay --to-session again --compare --only
robot/target --only cmd` publishes the recorded 1 kHz targets and commands at their recorded
publish times; the robot bridge, run in isolation on recorded input, follows them. Its path is
a function of the targets and of the tick that first uses each: a target applied a tick late
moves the commanded pose by at most v·1 ms (0.1 mm at the line's 94 mm/s peak), so 1 mm holds
unless a process stalls for ~10 ms.

**Sync + robot** (held to 2.5 mm; issue 8): the replay publishes
the increments, grip and commands into a fresh sync + robot. The robot host's output depends,
causally, on when its inputs arrive, not only on their timestamps: the sync's target carries its
newest estimate forward (at most 75 ms past its sample) until the next increment arrives and
blends onto that one from the tick it arrived. A loaded host held some live increments 20-100 ms,
which bends the live path by millimetres; a replay sent at the recorded publish times did not bend
it alike (2-13 mm apart). So the replay sends each increment when the recorded sync took it (the
first recorded target showing it, less the run's typical delivery time; see
``as_the_robot_host_took_them``), from a real-time thread with the file read beforehand (reading a
chunk mid-replay had made it 40-100 ms late), and reports when the replayed sync took them
against the recorded instants; quiet, the takes agree within ~1.5 ms (p95).

How the paths are aligned: the replay maps every timestamp of the recording through one clock
(recorded instant + a constant offset), so the replayed messages carry the recorded source
instants, shifted, and the second robot's states map back onto the recording's time with the same
offset. Each recorded robot state is compared with the replayed TCP path interpolated at the
same recorded instant. That both robots followed the same inputs at the same instants is
checked on the states' ``source_ts_ns`` (mapped back the same way): the share of the recorded
engaged states' source instants that replayed states derive from too (counting only those the
recording holds: on a loaded host the router may drop samples for the recorder's link).
What the host's timing costs is measured, not excused: a replayed target or increment taken δ
later (or earlier) than the recorded one moves the path by at most v·δ (v: the recorded TCP's
peak speed), so each test allows its base tolerance plus v times the largest take offset the
replay itself reports (and one increment period where the recording misses increments the
recorded sync took). A faithful replay on a quiet host gets the base tolerance; a loaded one a
little more; one whose offsets would allow more than ``MAX_ALLOWANCE_MM`` (a stall of tens of
ms in the replay's real-time thread) fails, as does any replay that loses or misplaces inputs.
"""

import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from teleop.recording.compare import ROBOT_BRIDGE_INPUTS, recorded_robot_states
from teleop.stack import ServiceSpec, Stack
from teleop.up import StackOptions
from tests.integration.test_integration_stack import write_line_path

pytestmark = pytest.mark.integration
TELEOP = str(Path(sys.executable).with_name("teleop"))
#: The most the measured timing may add to a test's tolerance [mm]: v·δ for δ ≈ 50 ms at the
#: line's peak speed (94 mm/s); on a quiet host the takes agree within 1-4 ms (0.1-0.4 mm).
MAX_ALLOWANCE_MM = 5.0
#: The increments' period [ms]: a missing increment leaves the sync on the previous one this long.
INCREMENT_PERIOD_MS = 20.0
SUMMARY = re.compile(
    r"robot path: (\d+) recorded states over ([\d.]+) s, TCP travel ([\d.]+) mm; "
    r"replayed path within ([\d.]+) mm .*?; (\d+)% of the recorded source instants shared"
)
ROBOT_ALONE = [arg for key in ROBOT_BRIDGE_INPUTS for arg in ("--only", key)]


@pytest.fixture(scope="module")
def live_recording(tmp_path_factory) -> Path:
    """A live run of the line, recorded; its services stopped."""
    tmp_path = tmp_path_factory.mktemp("roundtrip")
    opts = StackOptions(
        session="live",
        path=write_line_path(tmp_path / "line.csv", hold_s=1.0),
        profile="ideal",
        filter="best",
        duration_s=10.5,
    )
    specs = opts.specs_by_name()
    ingest = specs["ingest"]
    ingest.args += ["--wait-for", "robot,sync,kinematics,recorder"]
    mcap = tmp_path / "run.mcap"
    with Stack("live", log_dir=tmp_path / "logs") as stack:
        flags = ["-m", "client", "-e", stack.endpoint, "--no-multicast-scouting"]
        live = [stack.start(specs[name]) for name in ("robot", "sync", "kinematics")]
        with open(tmp_path / "logs" / "record.log", "wb") as record_log:
            recorder = subprocess.Popen(
                [TELEOP, "record", str(mcap), *flags, "--session", "live"],
                stdout=record_log,
                stderr=subprocess.STDOUT,
            )
            try:
                stack.wait_alive(live)
                stack.start(ingest)
                assert stack.wait_exit("ingest", timeout_s=180) == 0
            finally:
                recorder.send_signal(signal.SIGINT)
                # 120 s: the recorder had written its file and printed its count, yet took over 30 s
                # to exit at a load average of 30 (zenoh session close, interpreter exit)
                assert recorder.wait(timeout=120) == 0
        for name in live:
            stack.procs[name].send_signal(signal.SIGTERM)
        for name in live:
            assert stack.procs[name].wait(timeout=120) == 0
    return mcap


def peak_speed_m_s(mcap: Path) -> float:
    """The recorded TCP's peak speed [m/s] (between its 100 Hz states)."""
    _, states = recorded_robot_states(mcap)
    states.sort(key=lambda s: s.measured_ts_ns)
    t = np.array([s.measured_ts_ns for s in states]) / 1e9
    p = np.array([s.ee_position_m for s in states])
    keep = np.diff(t) > 0
    return float((np.linalg.norm(np.diff(p, axis=0), axis=1)[keep] / np.diff(t)[keep]).max())


def _replay_into_fresh(
    mcap: Path, services: list[ServiceSpec], replay_args: list[str], max_deviation_mm: float = 1.0
) -> str:
    """Start ``services`` in session ``again``, replay the recording into it with --compare;
    the report."""
    with Stack("again", log_dir=mcap.parent / "logs-again") as stack:
        flags = ["-m", "client", "-e", stack.endpoint, "--no-multicast-scouting"]
        stack.wait_alive([stack.start(spec) for spec in services])
        replay = subprocess.run(
            [
                TELEOP,
                "replay",
                str(mcap),
                *flags,
                "--to-session",
                "again",
                "--compare",
                "--tolerance-mm",
                f"{max_deviation_mm:g}",
                *replay_args,
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    report = " ".join(replay.stderr.split())
    print(report)
    found = SUMMARY.search(report)
    assert found, report
    late_ms = float(re.search(r"at most ([\d.]+) ms late", report).group(1))
    applied = re.search(r"the replayed robot applied \d+ [a-z' ]+ within ([\d.]+) ms", report)
    assert applied, report  # the replayed robot followed the replayed inputs
    offset_ms = max(late_ms, float(applied.group(1)))
    took = re.search(r"the replayed sync took \d+ increments within ([\d.]+) ms", report)
    if took:
        offset_ms = max(offset_ms, float(took.group(1)))
    missing = re.search(
        r"the recording misses \d+ increments \(seq gaps\), (\d+) of them taken", report
    )
    if missing and int(missing.group(1)):
        offset_ms = max(offset_ms, INCREMENT_PERIOD_MS)
    allowance_mm = peak_speed_m_s(mcap) * offset_ms  # m/s · ms = mm
    print(f"timing allowance: {allowance_mm:.3f} mm ({offset_ms:.1f} ms at the peak speed)")
    compared, span_s, travel_mm, deviation_mm, shared_percent = (float(g) for g in found.groups())
    # The allowance excuses a deviation beyond the base tolerance, and only a bounded one; a path
    # within the base tolerance needs no excuse, however late the host took an input.
    assert deviation_mm < max_deviation_mm or allowance_mm <= MAX_ALLOWANCE_MM, (
        f"the replay went {offset_ms:.0f} ms off: {report}"
    )
    assert compared > 400 and span_s > 4.0, (
        report
    )  # the whole engagement: from the engage to the final hold
    assert travel_mm > 95.0, report  # the robot drew the 10 cm line
    assert deviation_mm < max_deviation_mm + allowance_mm, report
    assert shared_percent >= 90, report  # both robots followed the same inputs at the same instants
    # the replay's own verdict (--tolerance-mm) is the base one: only the allowance may excuse it
    assert replay.returncode == 0 or deviation_mm >= max_deviation_mm, report
    return report


def test_a_replayed_recording_drives_a_fresh_robot_along_the_recorded_path_within_1mm(
    live_recording,
):
    report = _replay_into_fresh(
        live_recording, [ServiceSpec("robot", session="again")], ROBOT_ALONE
    )
    assert (
        "the replayed sync" not in report
    )  # no sync ran: the robot alone followed the recorded targets


def test_replayed_increments_drive_a_fresh_sync_and_robot_along_the_recorded_path_within_2_5mm(
    live_recording,
):
    # The sync's target depends on when each increment arrives (it carries the newest estimate
    # forward until the next comes), so its replay is held to 2.5 mm, not the robot's 1 mm:
    # 0.07-0.14 mm max on a quiet host and beside normal-priority CPU hogs (five runs, 2026-12-14);
    # 1.0-1.5 mm in 3 of 14 runs beside other processes' real-time loops (the session before); a
    # replay that loses or misplaces increments is off by tens of mm. A loaded host's late takes are
    # allowed for as measured (the module doc).
    report = _replay_into_fresh(
        live_recording,
        [
            ServiceSpec("robot", session="again"),
            ServiceSpec("sync", ["--filter", "best"], session="again"),
        ],
        [],
        max_deviation_mm=2.5,
    )
    assert "the replayed sync took" in report  # the sync ran and took the replayed increments

"""Bad input injected into the running stack while the robot is engaged and the operator holds.

Each payload is put on a key the pipeline reads: NaN and non-unit quaternions, wrong EMG channel
counts, out-of-range values, oversized and truncated payloads, unknown schema versions, stale
(replayed or late) messages and random bytes. Every subscriber must count each one and drop it
(schema failures in its bus ``dropped:<key>`` counter with a log line naming the key; stale
messages in the stream bookkeeping of kinematics, sync and emg), no service may die, and the
robot must not move or report an invalid target.
"""

from __future__ import annotations

import json
import random
import time
from collections import Counter

import zenoh

from common.bus import MAX_PAYLOAD_BYTES
from teleop.faults.checks import drift_m, statuses
from teleop.faults.harness import FaultHarness
from teleop.up import PIPELINE

#: Who subscribes to what (key suffix after teleop/<s>/ -> services), for the expected counts.
SUBSCRIBERS: dict[str, tuple[str, ...]] = {
    "imu/upper": ("kinematics",),
    "imu/forearm": ("kinematics",),
    "emg/raw": ("emg",),
    "emg/model": ("emg",),
    "grip": ("sync",),
    "arm/increment": ("sync",),
    "robot/state": ("sync",),
    "robot/target": ("robot",),
    "cmd": ("sync", "robot", "kinematics"),
}
#: Stale messages are valid JSON: the service's own bookkeeping counts them (counter per key).
STALE_COUNTERS = {
    "imu/upper": ("kinematics", "dropped_stale_upper"),
    "imu/forearm": ("kinematics", "dropped_stale_forearm"),
    "arm/increment": ("sync", "increments_out_of_order"),
    "emg/raw": ("emg", "dropped_stale"),
}
#: How long the services' counters may take to show every payload [s]: waited for, so only a
#: stack whose stats are late (a loaded host) uses it.
COUNT_TIMEOUT_S = 10.0
#: The robot must stay within this while the garbage flows [m].
MAX_DRIFT_M = 0.0002
#: The garbage flows from this long after the operator stopped [s]: the robot has then settled
#: (the best filter's acceleration state rings out over about a second after a stop, 0.3 mm
#: half a second after it), so any motion in the window is the garbage's doing.
SETTLE_S = 1.0
#: How long the robot is watched from the first payload on [s] (injection, then this much more).
WATCH_S = 0.5


def _header(session: str, seq: int, ts_ns: int) -> dict:
    return {
        "schema_version": 1,
        "session": session,
        "seq": seq,
        "source_ts_ns": ts_ns,
        "publish_ts_ns": 0,
    }


def valid_messages(session: str, now_ns: int) -> dict[str, dict]:
    """One well-formed message per key (as dicts), for the mutations to break."""
    h = _header(session, 10**9, now_ns)
    return {
        "imu/upper": {**h, "band": "upper", "quaternion": [1.0, 0.0, 0.0, 0.0]},
        "imu/forearm": {**h, "band": "forearm", "quaternion": [1.0, 0.0, 0.0, 0.0]},
        "emg/raw": {**h, "samples": [[0] * 8, [0] * 8], "sample_rate_hz": 200.0},
        "emg/model": {**h, "skops_b64": "AAAA"},
        "grip": {**h, "probability": 0.2, "closed": False},
        "arm/increment": {
            **h,
            "delta_p_m": [0.0, 0.0, 0.0],
            "delta_q": [1.0, 0.0, 0.0, 0.0],
            "wrist_position_m": [0.4, 0.0, -0.05],
            "forearm_quaternion": [1.0, 0.0, 0.0, 0.0],
            "prev_seq": 10**9 - 1,
        },
        "robot/state": {
            **h,
            "measured_ts_ns": now_ns,
            "joint_positions_rad": [0.0] * 7,
            "ee_position_m": [0.3, 0.0, 0.5],
            "ee_quaternion": [0.0, 1.0, 0.0, 0.0],
            "gripper_width_m": 0.08,
            "status": 0,
            "engaged": True,
        },
        "robot/target": {
            **h,
            "position_m": [0.3, 0.0, 0.5],
            "quaternion": [0.0, 1.0, 0.0, 0.0],
            "gripper_closed": False,
            "engaged": True,
        },
        "cmd": {**h, "kind": "engage", "issuer": "bench-faults"},
    }


def _dumps(d: dict) -> bytes:
    return json.dumps(d, allow_nan=True).encode()  # NaN as the bare token a broken encoder writes


def bad_payloads(session: str, now_ns: int, rng: random.Random) -> list[tuple[str, str, bytes]]:
    """(category, key suffix, payload) of every schema-invalid payload to inject."""
    v = valid_messages(session, now_ns)
    nan = float("nan")
    out: list[tuple[str, str, bytes]] = []

    def add(category: str, suffix: str, **changes) -> None:
        out.append((category, suffix, _dumps({**v[suffix], **changes})))

    add("nan_quaternion", "imu/upper", quaternion=[nan, 0.0, 0.0, 0.0])
    add("nan_quaternion", "arm/increment", forearm_quaternion=[nan, 0.0, 0.0, 0.0])
    add("nan_quaternion", "robot/target", quaternion=[nan, 1.0, 0.0, 0.0])
    add("non_unit_quaternion", "imu/forearm", quaternion=[2.0, 0.0, 0.0, 0.0])
    add("non_unit_quaternion", "arm/increment", delta_q=[3.0, 0.0, 0.0, 0.0])
    add("non_unit_quaternion", "robot/target", quaternion=[0.0, 0.5, 0.0, 0.0])
    add("wrong_channel_count", "emg/raw", samples=[[0] * 7, [0] * 7])
    add("wrong_channel_count", "emg/raw", samples=[[0] * 9])
    add("out_of_range", "emg/raw", samples=[[300] + [0] * 7])
    add("out_of_range", "grip", probability=1.7)
    add("out_of_range", "robot/target", seq=-5)
    add("out_of_range", "imu/upper", source_ts_ns=2**64)
    add("out_of_range", "robot/state", status=42)
    add("unknown_schema_version", "robot/target", schema_version=2)
    add("unknown_schema_version", "cmd", schema_version=99)
    add("unknown_schema_version", "imu/forearm", schema_version=0)
    for suffix in ("robot/target", "arm/increment", "cmd"):
        whole = _dumps(v[suffix])
        out.append(("truncated", suffix, whole[: len(whole) // 2]))
    for suffix in ("robot/target", "imu/upper"):
        out.append(("oversized", suffix, b'{"pad": "' + b"x" * (MAX_PAYLOAD_BYTES + 1000) + b'"}'))
    for suffix in SUBSCRIBERS:
        out.append(("random_bytes", suffix, rng.randbytes(rng.randint(1, 512))))
    return out


def stale_payloads(h: FaultHarness, now_ns: int) -> list[tuple[str, str, bytes]]:
    """Valid messages that are too old: an IMU sample per band stamped 10 s ago, an increment
    the bench received about 4 s ago (replayed), an EMG frame stamped 10 s ago."""
    v = valid_messages(h.keys.session, now_ns - 10_000_000_000)
    old_increment = h.probe.increments[-200][1]
    return [
        ("stale_timestamp", "imu/upper", _dumps(v["imu/upper"])),
        ("stale_timestamp", "imu/forearm", _dumps(v["imu/forearm"])),
        ("stale_timestamp", "emg/raw", _dumps(v["emg/raw"])),
        ("stale_timestamp", "arm/increment", old_increment.model_dump_json().encode()),
    ]


def _counter(h: FaultHarness, service: str, name: str) -> int:
    return h.probe.counters(service).get(name, 0)


def run(h: FaultHarness, seed: int = 7) -> dict:
    path, clock, probe, keys = h.path, h.clock, h.probe, h.keys
    j = path.next_hold(clock.now_s(), lead_s=SETTLE_S, room_s=WATCH_S + 0.25)
    h.wait_path(path.move_end(j) + SETTLE_S)
    start_ns = time.time_ns()
    h.probe.wait_stats_after(start_ns - 1_100_000_000, list(PIPELINE))
    bad = bad_payloads(keys.session, start_ns, random.Random(seed))
    stale = stale_payloads(h, start_ns)
    before_dropped = {
        (s, k): _counter(h, s, f"dropped:{keys.prefix}/{k}")
        for k, ss in SUBSCRIBERS.items()
        for s in ss
    }
    before_stale = {k: _counter(h, s, c) for k, (s, c) in STALE_COUNTERS.items()}
    restarts_before = dict(h.stack.restarts)
    for _, suffix, payload in bad + stale:
        h.stack.session.put(
            f"{keys.prefix}/{suffix}", payload, congestion_control=zenoh.CongestionControl.BLOCK
        )
    sent_ns = time.time_ns()
    h.sleep(WATCH_S)
    window_end_ns = (
        time.time_ns()
    )  # the robot's motion is judged up to here (the operator still holds)

    expected = Counter(suffix for _, suffix, _ in bad)

    def dropped() -> dict[str, dict[str, int]]:
        return {
            suffix: {
                s: _counter(h, s, f"dropped:{keys.prefix}/{suffix}") - before_dropped[(s, suffix)]
                for s in services
            }
            for suffix, services in SUBSCRIBERS.items()
        }

    def stale_dropped() -> dict[str, int]:
        return {
            suffix: _counter(h, s, c) - before_stale[suffix]
            for suffix, (s, c) in STALE_COUNTERS.items()
        }

    # Counts as the services' next stats report them; on a loaded host a big payload may take a
    # while to reach a subscriber, so wait (a little) for the counters rather than the clock.
    deadline = time.monotonic() + COUNT_TIMEOUT_S
    while True:
        h.probe.wait_stats_after(time.time_ns(), list(PIPELINE), timeout_s=5.0)
        counted, stale_counted = dropped(), stale_dropped()
        done = all(n >= expected[k] for k, per in counted.items() for n in per.values()) and all(
            n >= 1 for n in stale_counted.values()
        )
        if done or time.monotonic() > deadline:
            break
    missing: list[str] = [
        f"{service} counted {got} of {expected[suffix]} on {suffix}"
        for suffix, per in counted.items()
        for service, got in per.items()
        if got != expected[suffix]
    ]
    for suffix, (service, counter) in STALE_COUNTERS.items():
        if stale_counted[suffix] < 1:
            missing.append(f"{service} did not count the stale message on {suffix} ({counter})")
    unlogged = [
        f"{service}: {suffix}"
        for suffix, services in SUBSCRIBERS.items()
        for service in services
        if f"on {keys.prefix}/{suffix}:"
        not in (h.log_dir / f"{service}.log").read_text(errors="replace")
    ]
    states = probe.robot()
    robot = states.between(start_ns, window_end_ns)
    # the same span just before the first payload: how still the robot was without garbage
    before = states.between(2 * start_ns - window_end_ns, start_ns)
    seen = statuses(robot)
    died = [n for n in PIPELINE if h.stack.procs[n].poll() is not None or not h.stack.is_alive(n)]
    deaths = [
        e.service
        for e in probe.liveliness
        if not e.alive and start_ns <= e.epoch_ns <= window_end_ns
    ]
    ok = (
        not missing
        and not unlogged
        and not died
        and not deaths
        and h.stack.restarts == restarts_before
        and len(robot) > 0
        and drift_m(robot) <= MAX_DRIFT_M
        and "INVALID_TARGET" not in seen
    )
    return {
        "pass": bool(ok),
        "payloads": len(bad) + len(stale),
        "categories": dict(Counter(c for c, _, _ in bad + stale)),
        "injection_s": round((sent_ns - start_ns) / 1e9, 3),
        "dropped_per_key": counted,
        "stale_dropped_per_key": stale_counted,
        "not_counted": missing,
        "keys_without_log_line": unlogged,
        "services_died": died + deaths,
        "robot_drift_mm": round(1e3 * drift_m(robot), 4),
        "robot_drift_before_mm": round(1e3 * drift_m(before), 4),
        "robot_statuses": seen,
    }

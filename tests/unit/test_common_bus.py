"""The typed bus without a router: the --cfg flag's checks and strict decoding."""

from common.bus import Bus
from common.zenoh_args import build_config
from schemas.keys import SessionKeys
from schemas.messages import GripState

KEYS = SessionKeys("bus_test")


def test_cfg_flag_rejects_malformed_items():
    import pytest
    import typer

    with pytest.raises(typer.BadParameter):
        build_config(cfg=["no-colon"])
    with pytest.raises(typer.BadParameter):
        build_config(mode="satellite")
    conf = build_config(
        mode="client", connect=["tcp/127.0.0.1:1"], cfg=["scouting/multicast/enabled:false"]
    )
    assert conf.get_json("scouting/multicast/enabled") == "false"


def test_decode_is_strict_about_types_and_int64_range():
    bus = Bus(None, "rx")  # decode needs no session
    good = GripState(session="s", seq=1, source_ts_ns=2, probability=0.5, closed=True).model_dump()
    import json

    def enc(**change):
        return json.dumps({**good, **change}).encode()

    assert bus.decode(KEYS.grip, enc(), GripState) is not None
    assert bus.decode(KEYS.grip, enc(probability=1), GripState) is not None  # an int is a number
    for bad in (enc(probability=True), enc(seq="1"), enc(source_ts_ns=10**400), enc(seq=2**63)):
        assert bus.decode(KEYS.grip, bad, GripState) is None
    assert bus.dropped[KEYS.grip] == 4

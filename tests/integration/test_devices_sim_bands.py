"""`teleop bands assign` and the motion check on the simulated Myo bands, each watching them 4 s
in real time (the world: tests/unit/test_devices_sim_bands.py)."""

from __future__ import annotations

import asyncio

from typer.testing import CliRunner

from services.ingest.devices.myo_tools import decide_upper, rotation_rates
from sim.bands import FOREARM_ADDRESS, UPPER_ADDRESS, BandsParams
from teleop.cli import app
from tests.unit.test_devices_sim_bands import World


def test_assign_finds_the_shaken_band_and_saves_the_pair(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    with World(BandsParams(shake=True)) as world:
        result = CliRunner().invoke(
            app, ["bands", "assign", "--radio", world.sim.endpoint, "--watch", "4"]
        )
    assert result.exit_code == 0, result.output
    from services.ingest.devices import assignment

    saved = assignment.load()
    assert (saved.upper_address, saved.forearm_address, saved.radio) == (
        UPPER_ADDRESS,
        FOREARM_ADDRESS,
        world.sim.endpoint,
    )


def test_assign_with_the_bands_worn_swapped_assigns_by_motion(tmp_path):
    """The band with the 'upper' address sits on the forearm: the shaken one is the other."""
    with World(BandsParams(shake=True, swapped=True)) as world:
        rates = asyncio.run(rotation_rates(world.radio, [UPPER_ADDRESS, FOREARM_ADDRESS], 4.0))
    assert decide_upper(rates) == FOREARM_ADDRESS

"""The ingest service's settings: which device, and where to find it.

The recordings to replay (``--imu``, ``--emg-csv``) are inputs of one run, not settings, and stay
flags. Override any subset from a JSON or YAML file: ``python -m services.ingest --params
lab.yaml`` (e.g. the lab's band addresses);
``teleop params ingest --yaml`` writes one to start from.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from common.params import Params
from services.ingest.devices.lsl import DEFAULT_PREFIX

SOURCES = ("myo", "lsl", "csv")


class IngestParams(Params):
    """Parameters of the ingest service."""

    source: Literal[SOURCES] = Field(
        "myo",
        description="myo (two bands over Bluetooth LE), lsl (Lab Streaming Layer inlets) "
        "or csv (replay --imu and/or --emg-csv); the virtual operator is python -m sim",
    )
    upper_address: str | None = Field(
        None,
        max_length=64,
        description="Bluetooth address of the upper-arm Myo (source myo: needed)",
    )
    forearm_address: str | None = Field(
        None,
        max_length=64,
        description="Bluetooth address of the forearm "
        "Myo, which also streams EMG (source myo: needed)",
    )
    lsl_prefix: str = Field(
        DEFAULT_PREFIX,
        min_length=1,
        max_length=64,
        description="LSL stream names <prefix>-upper, -forearm, -emg (source lsl)",
    )

"""The viewer's tunables, with units. Where it logs to (``--rerun``) is a flag of each run.

Override any subset from a JSON or YAML file: ``python -m services.viewer --params FILE``;
``teleop params viewer --yaml`` writes one to start from.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from common.params import Params


class ViewerParams(Params):
    """Parameters of the viewer (units in each name)."""

    scale: Annotated[float, Field(gt=0, allow_inf_nan=False)] = Field(
        1.0,
        description="mapping scale of the sync (human wrist to robot "
        "TCP), to overlay the operator's wrist trail on the robot's [m/m]",
    )
    flush_hz: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = Field(
        10.0, description="how often the buffered messages are sent to rerun [Hz]"
    )

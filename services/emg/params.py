"""Every tunable of the emg service, with units, in one validated parameter set.

The model itself (window, hop, features, weights) is data trained by ``teleop emg train`` or the
stream calibration and carried in its skops file; these are the service's own settings. Override
any subset from a JSON or YAML file: ``python -m services.emg --params my_params.yaml``;
``teleop params emg --yaml`` writes one to start from.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from common.arm_model import ArmSide
from common.params import Params
from services.emg.configs import CONFIGS
from services.emg.decision import DECISIONS
from services.emg.model import StreamSpec


class EmgParams(Params):
    """Parameters of the emg service (units in each name)."""

    sample_rate_hz: Annotated[float, Field(gt=0, le=10_000, allow_inf_nan=False)] = Field(
        StreamSpec.sample_rate_hz,
        description="expected EMG sample rate; frames at another rate are dropped [Hz]",
    )
    decision: Literal[DECISIONS] | None = Field(
        None,
        description=f"decision rule ({', '.join(DECISIONS)}); null: the one stored in the model",
    )
    arm: ArmSide = Field(
        "right",
        description="the arm the forearm band is worn on; a model of the other arm's data is "
        "mirrored to it (services.emg.laterality)",
    )
    detector: Literal[tuple(CONFIGS)] = Field(
        "paper",
        description=f"detector configuration trained by --calibrate-stream ({', '.join(CONFIGS)})",
    )

    def spec(self) -> StreamSpec:
        return StreamSpec(sample_rate_hz=self.sample_rate_hz)

"""Every tunable of the synchroniser, with units, in one validated parameter set.

Positions are scaled from the shoulder frame Σ_S to the robot base frame Σ_MB (P1 aligns their
axes). The loop rates are the paper's (Algorithm 1) and stay constants of the node. Override any
subset from a JSON or YAML file: ``python -m services.sync --params my_params.yaml``;
``teleop params sync --yaml`` writes one to start from.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from common.params import Params, model_of_dataclass
from services.sync.filters.best import BestParams
from services.sync.gripper import GRIP_TIMEOUT_S, GripperLatch
from services.sync.smoother import Smoother, make_smoother
from services.sync.stream import NOMINAL_RATE_HZ, IncrementStream
from services.sync.synchroniser import Synchroniser

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]

#: BestFilter's tuning (services/sync/filters/best.py, ``BestParams``) as parameters; the noises,
#: speeds and the sample spacing divide, so they must be positive.
BestFilterParams = model_of_dataclass(
    BestParams,
    "BestFilterParams",
    **{
        name: {"gt": 0, "allow_inf_nan": False}
        for name in (
            "position_noise_m",
            "moving_speed_m_s",
            "orientation_noise_rad",
            "moving_angular_speed_rad_s",
            "min_sample_dt_s",
            "stale_s",
        )
    },
)


class SyncParams(Params):
    """Parameters of the synchroniser (units in each name)."""

    filter: Literal["paper", "best"] = Field(
        "best",
        description="smoother: paper (eq. 12-17, sliding average of N increments) "
        "or best (absolute pose, adaptive Kalman, prediction; its tuning under best)",
    )
    scale: Positive = Field(
        1.0, description="mapping scale, human wrist motion to robot TCP motion [m/m]"
    )
    window: Annotated[int, Field(ge=1, le=1000)] = Field(
        10, description="sliding-average window N of the paper filter [increments]"
    )
    engage_wait_s: Positive = Field(
        Synchroniser.ENGAGE_WAIT_S,
        description="longest wait for an increment sampled after the engage instant "
        "(arrival time) before the newest one is the reference [s]",
    )
    grip_timeout_s: Positive = Field(
        GRIP_TIMEOUT_S,
        description="no grasp decision for this long: the gripper holds, a stale episode is "
        "counted [s]",
    )
    increment_rate_hz: Positive = Field(
        NOMINAL_RATE_HZ,
        description="nominal rate of the arm increments, to judge them late or bunched [Hz]",
    )
    best: BestFilterParams = Field(
        default_factory=BestFilterParams, description="tuning of the best filter"
    )

    def smoother(self) -> Smoother:
        return make_smoother(self.filter, self.scale, self.window, best=self.best.to())

    def synchroniser(self) -> Synchroniser:
        return Synchroniser(
            self.smoother(),
            grip=GripperLatch(self.grip_timeout_s),
            stream=IncrementStream(self.increment_rate_hz),
            engage_wait_s=self.engage_wait_s,
        )

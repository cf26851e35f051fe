"""The interface every sync filter implements, and ``--filter paper|best``.

A smoother owns the target pose while the clutch is engaged. Frames: ``p_R``/``Q_R`` are the
end-effector target in the robot base Σ_MB; increments are in the shoulder frame Σ_S, which P1
aligns with Σ_MB, so no rotation between them is needed.

Threading: ``add`` runs on the 250 Hz check loop and ``tick`` on the 1 kHz control loop; the
caller (``Synchroniser``) serialises them with one lock.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from schemas.messages import ArmIncrement

#: ``tick`` returns (p_R [m], Q_R (w, x, y, z)) as tuples of Python floats: immutable, so the
#: caller may keep them, and ready for a message without conversion.
Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]


class Smoother(ABC):
    """Turns the 50 Hz increments into a target pose at every 1 kHz control tick.

    ``reset`` must come first: a smoother has no pose before it is engaged.
    """

    #: source_ts_ns of the newest increment that has influenced the pose the last tick returned.
    source_ts_ns: int = 0

    @abstractmethod
    def reset(self, p_r0, q_r0, reference: ArmIncrement) -> None:
        """Engage: the target starts at (p_R0 [m], Q_R0) and follows the arm's motion after
        ``reference`` (the newest increment received before engaging; its own Δ is not applied)."""

    @abstractmethod
    def add(self, increment: ArmIncrement) -> None:
        """Take one new increment (in sequence order; duplicates are filtered before)."""

    def track(self, increment: ArmIncrement) -> None:
        """An increment received while disengaged (also before the first ``reset``): the target
        does not follow it, but a filter may keep its estimate of the arm's pose current, so that
        engaging references a filtered pose rather than one noisy sample. The paper's filter
        ignores it (it only sums increments after engaging)."""
        return  # an optional hook: a no-op unless a subclass overrides it

    @abstractmethod
    def tick(self, now_ns: int) -> Pose:
        """The target pose at ``now_ns`` (epoch ns); called at 1 kHz, so it must stay cheap."""


FILTERS = ("paper", "best")


def make_smoother(
    name: str, scale: float = 1.0, window: int = 10, best=None, stylus: bool = False
) -> Smoother:
    """``--filter``: 'paper' (eq. 12-17, window N) or 'best' (absolute pose, Kalman, prediction;
    ``best``: its BestParams, default its defaults; ``stylus``: tuned for a haptic stylus' motion at
    ``scale`` instead of the wrist's)."""
    # Imported here: each filter module imports this one for the base class.
    from services.sync.filters.best import BestFilter, BestParams, stylus_params
    from services.sync.filters.paper import PaperFilter

    if name == "paper":
        return PaperFilter(scale=scale, window=window)
    if name == "best":
        if best is None:
            best = stylus_params(scale) if stylus else BestParams()
        return BestFilter(scale=scale, params=best)
    raise ValueError(f"unknown filter {name!r}: choose one of {', '.join(FILTERS)}")

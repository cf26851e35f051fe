"""A left-armed person: the mirror image of a right arm through the sagittal plane (y -> -y).

The body is mirror-symmetric, and so is physics: the person's left arm drawing a path P moves as
the mirror image of a right arm drawing the mirrored path M·P, M = diag(1, -1, 1), with every
random draw (heading offsets and drift, mount roll, tremor, pronation, sway) mirrored too. The
virtual operator therefore simulates the right arm on M·P (``sim.body`` and ``sim.sensor_model``
stay one-sided) and mirrors what leaves the world:

- positions: p -> M·p;
- orientations of a frame whose x runs along a segment and whose z is up in the reference pose:
  R -> M·R·M (x and z mirrored, y = z × x kept a right-handed frame), i.e. the quaternion
  (w, x, y, z) -> (w, -x, y, -z); this holds for measured band quaternions too (a heading Rz(ψ)
  becomes Rz(-ψ), a roll about the limb Rx(φ) becomes Rx(-φ));
- the forearm band's EMG: the pods go round the band in one sense about its x axis, which on the
  left forearm runs over the mirrored muscles: the person wears the logo pod on the back of the
  forearm on either arm (the recordings' protocol, "LED towards the back of the hand"), so the
  left arm's muscle under pod k is the right arm's under pod 2·LOGO_POD - k (mod 8).

This is the world's model of a left arm; the estimator (services) is told only the side.
"""

from __future__ import annotations

import numpy as np

#: Index (0-based, stream order) of the pod that carries the Myo's logo: pod 4 of 1-8.
LOGO_POD = 3
_QUATERNION_MIRROR = np.array([1.0, -1.0, 1.0, -1.0])
_POSITION_MIRROR = np.array([1.0, -1.0, 1.0])


def mirror_positions(p_m) -> np.ndarray:
    """M·p for positions (..., 3) [m, Σ_S]."""
    return np.asarray(p_m, dtype=float) * _POSITION_MIRROR


def mirror_quaternions(q) -> np.ndarray:
    """M·R·M as (w, x, y, z), for quaternions (..., 4)."""
    return np.asarray(q, dtype=float) * _QUATERNION_MIRROR


def mirrored_muscles(channels: int = 8) -> np.ndarray:
    """For each pod of the left forearm's band, the right forearm's pod over the same muscle."""
    return (2 * LOGO_POD - np.arange(channels)) % channels


class MirroredScript:
    """The right arm's script that mirrors ``script`` (a left arm's): its wrist path is M·P;
    everything else (the arm's lengths, the grip, the phases) is ``script``'s."""

    def __init__(self, script):
        self.script = script

    def wrist_position(self, t_s) -> np.ndarray:
        return mirror_positions(self.script.wrist_position(t_s))

    def __getattr__(self, name: str):
        if name == "script":  # not set yet (e.g. while copying): no recursion
            raise AttributeError(name)
        return getattr(self.script, name)

"""A closed-loop human operator: sees the scene late and noisily, reaches in submovements, corrects.

The person performing a task (``sim.task_operator`` is the open-loop script kept for regression
tests) looks at the robot and the objects, plans a reach from what they see, makes it, looks
again and corrects, as people do (Woodworth 1899; Meyer et al. 1988). Everything a person brings
is a parameter of :class:`OperatorParams`, with its source; the interface only decides what the
hand moves (the wrist in Σ_S with the armbands, a stylus with the haptic device) and at what
nominal scale.

Seeing
    The operator sees the scene (TCP, gripper opening and yaw, cube) ``visual_delay_s`` late:
    the latency of visually guided corrections. Each glance perceives positions with Gaussian
    noise, larger in depth (x, the line of sight from the operator's seat) than across it.
Reaching
    A reach is one minimum-jerk submovement (Flash & Hogan 1985) of the hand, lasting as Fitts'
    law (Shannon form) says for its distance and the target's tolerance. Its end misses by noise
    that grows with its length, more along the movement than across it, above a floor. After it
    ends the operator waits to see the gripper still, then looks again: within tolerance, the
    reach is done; otherwise a corrective submovement follows. Via points (over a wall) are
    passed without stopping: the next reach starts before the previous one ends.
Belief of the mapping
    The hand -> robot mapping the operator believes (a 3x3 matrix: the nominal scale, a gain
    error and a rotation about the vertical) starts off by a few percent and degrees, and after
    every reach is corrected towards the displacement they saw the robot make (error-based
    learning). It is never read from the robot's or the estimator's model.
Grasping
    When the gripper looks aligned with the cube (within ``aligned_m``, still), the operator
    squeezes after a reaction time, waits until they see the fingers closed, lifts, and looks:
    the cube still on the table is a missed grasp (they let go and try again). They relax over
    the target the same way. The squeeze is the intent the EMG follows (``sim.recorded_emg``).
Indexing (a stylus only)
    A hand target beyond the device's workspace makes the operator open the clutch, bring the
    stylus back to the centre and close it again before reaching on.

Times are seconds of path time (from ``sim.script.PATH_START_S``); positions metres, robot
targets in Σ_MB, hand positions in the hand's own frame (aligned with Σ_MB, as P1 sets Σ_S).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from common.task_layout import (
    CUBE_EDGE_M,
    TABLE_TOP_Z_M,
    FreeMotionLayout,
    HandoverLayout,
    Layout,
    PickAndPlaceLayout,
)
from sim.paths import min_jerk


@dataclass(frozen=True)
class OperatorParams:
    """Everything the simulated person brings, with its source. Draws are per trial (uniform)."""

    #: Latency of visually guided corrections [s]: responses to a seen hand displacement began
    #: 117 ms (direction) to 130-200 ms (distance) after it (Saunders & Knill, Exp Brain Res 2005,
    #: doi:10.1007/s00221-004-2064-1); 190-260 ms for the slower corrections of Keele & Posner
    #: (J Exp Psychol 1968). The issue asks 150-250 ms.
    visual_delay_s: tuple[float, float] = (0.15, 0.25)
    #: Perceived noise of the offset between the gripper and what it aims at, per glance, 1 SD [m]:
    #: across the line of sight and along it. Visual localisation is 2-3x less precise in depth
    #: than in azimuth (van Beers, Sittig & Denier van der Gon, J Neurophysiol 1999); a millimetre
    #: or a few at arm's length for things side by side.
    perception_sd_across_m: float = 0.001
    perception_sd_depth_m: float = 0.0025
    #: A thing's position on its own (where the gripper is, to learn the mapping) is judged this
    #: many times less precisely than its offset from a neighbour (van Beers et al. 1999: ~5-10 mm).
    absolute_perception_factor: float = 3.0
    #: Perceived yaw noise per glance, 1 SD [rad] (the gripper's and the cube's: 2°).
    perception_sd_yaw_rad: float = np.radians(2.0)
    #: Fitts' law, Shannon form MT = a + b·log2(D/W + 1) (MacKenzie, Human-Computer Interaction
    #: 1992; Fitts 1954), D the distance seen, W twice the tolerance: a [s], b [s/bit]. Arm pointing
    #: in 3-D gives b about 0.1-0.2 s/bit
    #: (Murata & Iwase, Hum Mov Sci 2001, doi:10.1016/S0167-9457(01)00058-6).
    fitts_a_s: float = 0.2
    fitts_b_s_per_bit: float = 0.12
    #: Submovement end-point noise, 1 SD as a fraction of its length, along and across the
    #: movement: extent varies more than direction (Gordon, Ghilardi & Ghez, Exp Brain Res 1994);
    #: the SD grows linearly with the submovement's speed (Meyer et al., Psychol Rev 1988).
    endpoint_sd_along: float = 0.06
    endpoint_sd_across: float = 0.03
    #: Hand positioning floor, 1 SD [m]: the whole arm (wrist) and the fingertips on a stylus
    #: (physiological tremor and steadiness, 50-100 µm
    #: at the fingertip; Riviere et al., IEEE TRA 2003).
    endpoint_floor_wrist_m: float = 0.001
    endpoint_floor_stylus_m: float = 1e-4
    #: Initial belief of the mapping: gain error and rotation about the vertical, uniform ±
    #: (a few cm over a 30 cm reach, a few degrees; the issue's brief).
    belief_gain_error: float = 0.12
    belief_rotation_error_rad: float = np.radians(6.0)
    #: Fraction of a seen mapping error corrected after each reach: single-trial adaptation to
    #: visuomotor perturbations retains 10-30 % of the error (Thoroughman & Shadmehr, Nature 2000;
    #: Cheng & Sabes, J Neurophysiol 2007); within a task, with the robot in view, the upper end.
    belief_learning_rate: float = 0.3
    #: Simple reaction time to a seen event (the gripper aligned, closed, open) [s]: about 190-250
    #: ms for light (Welford, Reaction Times 1980; Laming 1968 ~220 ms). The issue asks 200-300 ms.
    reaction_s: tuple[float, float] = (0.2, 0.3)
    #: Seen gripper "still" below this speed [m/s] (over the last 0.1 s of what is seen).
    still_speed_m_s: float = 0.02
    #: A glance looks at the scene over this long to judge motion [s].
    motion_window_s: float = 0.1
    #: Task tolerances the operator aims for [m]: a waypoint (the task's is 2.5 cm), the gripper
    #: "aligned" over the cube or the mark (horizontal, vertical), a via point, a hover point.
    waypoint_tolerance_m: float = 0.012
    aligned_m: tuple[float, float] = (0.006, 0.008)
    via_tolerance_m: float = 0.03
    hover_tolerance_m: float = 0.015
    #: Gripper yaw within this of the cube's before descending [rad] (stylus only: the armband's
    #: gripper yaw comes with the forearm).
    aligned_yaw_rad: float = np.radians(6.0)
    #: The next reach begins at this fraction of a via reach (the hand does not stop there).
    via_overlap: float = 0.3
    #: Longest wait to see the fingers closed or open before going on anyway [s].
    grip_wait_s: float = 3.0


@dataclass(frozen=True)
class View:
    """What is in front of the operator at ``t_s`` (truth; perception adds its noise)."""

    t_s: float
    tcp_m: np.ndarray  # [m, Σ_MB]
    gripper_yaw_rad: float  # of the fingers' axis about the vertical
    gripper_width_m: float
    cube_m: np.ndarray | None = None
    cube_yaw_rad: float | None = None


@dataclass(frozen=True)
class Submovement:
    """One minimum-jerk stroke of the hand (and of the stylus' yaw)."""

    start_s: float
    duration_s: float
    delta_m: np.ndarray
    delta_yaw_rad: float = 0.0
    kind: str = "primary"  # primary, correction, via, index
    robot_target_m: np.ndarray | None = None  # what it aimed at, as perceived [m, Σ_MB]


@dataclass(frozen=True)
class Hand:
    """The effector the person moves: its nominal scale to the robot, positioning floor, whether it
    turns the gripper's yaw, and its workspace (None: the arm's reach is the limit)."""

    name: str
    scale: float
    floor_m: float
    turns_yaw: bool
    workspace_radius_m: float | None = None  # a cylinder about the depth axis x [m]
    workspace_half_depth_m: float | None = None

    def in_workspace(self, h_m: np.ndarray, margin_m: float = 0.0) -> bool:
        """Whether hand displacement ``h_m`` from the workspace's centre [m] lies inside it."""
        if self.workspace_radius_m is None:
            return True
        return bool(
            np.hypot(h_m[1], h_m[2]) <= self.workspace_radius_m - margin_m
            and abs(h_m[0]) <= self.workspace_half_depth_m - margin_m
        )


def wrist(params: OperatorParams = OperatorParams()) -> Hand:
    return Hand("wrist", 1.0, params.endpoint_floor_wrist_m, turns_yaw=False)


#: Omega.7 translational workspace: a cylinder 160 mm across and 110 mm deep (Force Dimension's
#: data sheet; the paper's Sec. IV), its axis along the depth x.
OMEGA7_RADIUS_M = 0.080
OMEGA7_HALF_DEPTH_M = 0.055


def stylus(scale: float, params: OperatorParams = OperatorParams()) -> Hand:
    return Hand(
        "stylus",
        scale,
        params.endpoint_floor_stylus_m,
        turns_yaw=True,
        workspace_radius_m=OMEGA7_RADIUS_M,
        workspace_half_depth_m=OMEGA7_HALF_DEPTH_M,
    )


class HandPath:
    """The hand's displacement [m], yaw [rad], grip and clutch against path time: a sum of
    submovements that the operator appends while the path runs (``sim.paths.WristPath``)."""

    duration_s = float("inf")

    def __init__(self) -> None:
        self.strokes: list[Submovement] = []
        self.grip_changes: list[tuple[float, bool]] = []  # (path time, squeeze) in time order
        self.clutch: list[tuple[float, bool]] = []  # (path time, engaged) of indexing

    def _progress(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if not self.strokes:
            return np.zeros((len(t), 0))
        starts = np.array([s.start_s for s in self.strokes])
        durations = np.array([s.duration_s for s in self.strokes])
        return min_jerk((t[:, None] - starts[None]) / durations[None])

    def displacement(self, t_s) -> np.ndarray:
        progress = self._progress(t_s)
        if not self.strokes:
            return np.zeros((progress.shape[0], 3))
        return progress @ np.array([s.delta_m for s in self.strokes])

    def yaw(self, t_s) -> np.ndarray:
        progress = self._progress(t_s)
        if not self.strokes:
            return np.zeros(progress.shape[0])
        return progress @ np.array([s.delta_yaw_rad for s in self.strokes])

    def grip(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        closed = np.zeros(len(t), dtype=bool)
        for at, squeeze in self.grip_changes:
            closed[t >= at] = squeeze
        return closed

    @property
    def end_m(self) -> np.ndarray:
        return np.sum([s.delta_m for s in self.strokes], axis=0) if self.strokes else np.zeros(3)

    @property
    def end_yaw_rad(self) -> float:
        return float(sum(s.delta_yaw_rad for s in self.strokes))

    @property
    def busy_until_s(self) -> float:
        return max((s.start_s + s.duration_s for s in self.strokes), default=0.0)


# -- what the task asks, step by step ------------------------------------------------------------
@dataclass
class Step:
    kind: str  # reach, via, squeeze, relax, check_lifted, done
    target_m: np.ndarray | None = None  # robot target [m, Σ_MB] (cube-relative steps: None)
    tolerance_m: tuple[float, float] = (0.015, 0.015)  # horizontal, vertical
    above_cube_m: float | None = None  # target = the cube as seen + this height (grasp steps)
    up_m: float | None = None  # target = this far above the gripper where the step begins (lifting)
    yaw_from_cube: bool = False


#: Heights of the grasp sequence [m]: TCP above the cube's centre when squeezing, approach and
#: lift heights above it; the release height above the cube's resting centre.
GRASP_ABOVE_CENTRE_M = 0.005
APPROACH_M = 0.08
LIFT_M = 0.10
RELEASE_ABOVE_REST_M = 0.008


def _grasp_steps(p: OperatorParams) -> list[Step]:
    hover = (p.hover_tolerance_m, p.hover_tolerance_m)
    return [
        Step("reach", above_cube_m=APPROACH_M, tolerance_m=hover, yaw_from_cube=True),
        Step(
            "reach", above_cube_m=GRASP_ABOVE_CENTRE_M, tolerance_m=p.aligned_m, yaw_from_cube=True
        ),
        Step("squeeze"),
        Step("reach", up_m=LIFT_M - GRASP_ABOVE_CENTRE_M, tolerance_m=(0.03, 0.03)),
        Step("check_lifted"),
    ]


def _place_steps(p: OperatorParams, centre_m: np.ndarray) -> list[Step]:
    release = centre_m + [0.0, 0.0, GRASP_ABOVE_CENTRE_M + RELEASE_ABOVE_REST_M]
    hover = (p.hover_tolerance_m, p.hover_tolerance_m)
    return [
        Step("reach", release + [0.0, 0.0, LIFT_M], hover),
        Step("reach", release, p.aligned_m),
        Step("relax"),
        Step("reach", release + [0.0, 0.0, LIFT_M], (0.03, 0.03)),
        Step("done"),
    ]


def task_steps(scene: Layout, p: OperatorParams, start_tcp_m: np.ndarray) -> list[Step]:
    """What the operator sets out to do in ``scene`` (as they understand the instructions)."""
    from sim.task_operator import over_walls  # the route over a wall: where a person lifts the hand

    if isinstance(scene, FreeMotionLayout):
        steps, at = [], np.asarray(start_tcp_m, dtype=float)
        for point in scene.waypoints_m:
            steps += [
                Step("via", via, (p.via_tolerance_m,) * 2)
                for via in over_walls(at, point, scene.obstacles)
            ]
            steps.append(Step("reach", np.asarray(point), (p.waypoint_tolerance_m,) * 2))
            at = point
        return steps + [Step("done")]
    if isinstance(scene, HandoverLayout):
        palm_top = scene.palm.center_m + [0.0, 0.0, scene.palm.half_size_m[2]]
        return _grasp_steps(p) + _place_steps(p, palm_top + [0.0, 0.0, scene.cube.edge_m / 2])
    if isinstance(scene, PickAndPlaceLayout):
        centre = np.array(
            [scene.target_m[0], scene.target_m[1], TABLE_TOP_Z_M + scene.cube.edge_m / 2]
        )
        return _grasp_steps(p) + _place_steps(p, centre)
    raise ValueError(f"no steps for {scene!r}")


def _fold_yaw(yaw_rad: float, reference_rad: float) -> float:
    """The cube's yaw (a cube looks the same every 90°) nearest to ``reference_rad``."""
    return reference_rad + (yaw_rad - reference_rad + np.pi / 4) % (np.pi / 2) - np.pi / 4


class ClosedLoopOperator:
    """The person of the module doc performing ``scene`` with ``hand``; call :meth:`see` with every
    view of the scene (in time order) and :meth:`think` to let them act up to a path time.

    ``think(t)`` decides from what was seen at ``t - visual delay``; the submovements and grip
    changes it appends start at ``t`` or later, so a caller may run the hand's simulation ahead of
    the views by up to the visual delay.
    """

    def __init__(
        self,
        scene: Layout,
        hand: Hand,
        start_tcp_m: np.ndarray,
        rng: np.random.Generator,
        params: OperatorParams = OperatorParams(),
    ):
        self.scene, self.hand, self.params, self.rng = scene, hand, params, rng
        self.delay_s = float(rng.uniform(*params.visual_delay_s))
        #: What the person believes the interface does (``belief``):
        #: gain and turn about the vertical.
        self.gain = 1.0 + float(rng.uniform(-params.belief_gain_error, params.belief_gain_error))
        self.turn_rad = float(
            rng.uniform(-params.belief_rotation_error_rad, params.belief_rotation_error_rad)
        )
        self.path = HandPath()
        self.steps = task_steps(scene, params, start_tcp_m)
        self.step_index = 0
        self.views: deque[View] = deque()
        self.grasp_attempts = 0
        self.indexings = 0
        self._wait_until_s = 0.0  # no decision before this path time
        self._squeezing = False
        self._grip_since_s: float | None = None
        self._last_plan: tuple[np.ndarray, np.ndarray] | None = (
            None  # (robot seen, hand end) at the last reach
        )
        self._step_strokes = 0  # submovements made for the current step

    # -- the eyes --------------------------------------------------------------------------------
    def see(self, view: View) -> None:
        self.views.append(view)
        horizon = view.t_s - self.params.visual_delay_s[1] - 2 * self.params.motion_window_s
        while len(self.views) > 2 and self.views[1].t_s <= horizon:
            self.views.popleft()

    def _seen(self, t_s: float) -> View | None:
        """The newest view at or before ``t_s``."""
        best = None
        for v in self.views:
            if v.t_s > t_s:
                break
            best = v
        return best

    def _perceive(self, p_m: np.ndarray, absolute: bool = False) -> np.ndarray:
        """A position (``absolute``) or the offset between two things in view, as seen once."""
        p = self.params
        k = p.absolute_perception_factor if absolute else 1.0
        return p_m + k * self.rng.normal(
            0.0, [p.perception_sd_depth_m, p.perception_sd_across_m, p.perception_sd_across_m]
        )

    def _still(self, t_s: float) -> bool:
        now, before = self._seen(t_s), self._seen(t_s - self.params.motion_window_s)
        if (
            now is None
            or before is None
            or now.t_s - before.t_s < 0.5 * self.params.motion_window_s
        ):
            return False
        speed = np.linalg.norm(now.tcp_m - before.tcp_m) / (now.t_s - before.t_s)
        width_rate = abs(now.gripper_width_m - before.gripper_width_m) / (now.t_s - before.t_s)
        return bool(speed < self.params.still_speed_m_s and width_rate < 0.01)

    # -- the mind --------------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.steps[self.step_index].kind == "done"

    @property
    def step(self) -> Step:
        return self.steps[self.step_index]

    def think(self, t_s: float) -> None:
        """Act at path time ``t_s`` on what was seen at ``t_s`` - the visual delay."""
        if self.finished or t_s < self._wait_until_s:
            return
        seen_t = t_s - self.delay_s
        view = self._seen(seen_t)
        if view is None:
            return
        step = self.step
        if step.kind == "via":  # on the way: no look, the next reach starts before this one ends
            self._reach(t_s, step.target_m, step, view, via=True)
            self._advance()
            return
        if t_s < self.path.busy_until_s + self.delay_s or not self._still(seen_t):
            return  # wait to see the hand's last movement's result, and the robot at rest
        if step.kind == "reach":
            self._look_and_reach(t_s, step, view)
        elif step.kind in ("squeeze", "relax"):
            self._grip(t_s, step.kind == "squeeze", view)
        elif step.kind == "check_lifted":
            self._check_lifted(t_s, view)

    def _advance(self) -> None:
        self.step_index += 1
        self._step_strokes = 0

    def _target(self, step: Step, view: View) -> np.ndarray:
        """Where the step aims, as perceived now (a lift's aim is fixed where it begins)."""
        if step.up_m is not None and step.target_m is None:
            step.target_m = view.tcp_m + [0.0, 0.0, step.up_m]
        if step.above_cube_m is None:
            return step.target_m
        return view.cube_m + [0.0, 0.0, step.above_cube_m]

    def _look_and_reach(self, t_s: float, step: Step, view: View) -> None:
        tcp = self._perceive(view.tcp_m, absolute=True)
        self._learn(tcp)
        error = self._perceive(self._target(step, view) - view.tcp_m)
        target = tcp + error
        yaw_error = 0.0
        if step.yaw_from_cube and self.hand.turns_yaw and view.cube_yaw_rad is not None:
            seen_yaw = view.gripper_yaw_rad + self.rng.normal(
                0.0, self.params.perception_sd_yaw_rad
            )
            cube_yaw = view.cube_yaw_rad + self.rng.normal(0.0, self.params.perception_sd_yaw_rad)
            yaw_error = _fold_yaw(cube_yaw, seen_yaw) - seen_yaw
        h_tol, v_tol = step.tolerance_m
        if (
            np.hypot(*error[:2]) <= h_tol
            and abs(error[2]) <= v_tol
            and abs(yaw_error) <= self.params.aligned_yaw_rad
        ):
            self._advance()
            return
        self._reach(t_s, target, step, view, yaw_error=yaw_error, tcp_seen=tcp)

    def _reach(
        self,
        t_s: float,
        target_m: np.ndarray,
        step: Step,
        view: View,
        via: bool = False,
        yaw_error: float = 0.0,
        tcp_seen: np.ndarray | None = None,
    ) -> None:
        """Append a submovement from the hand's planned end towards robot ``target_m``."""
        p = self.params
        if tcp_seen is None:  # chained onto a reach not yet seen: where it should bring the robot
            tcp_seen, hand_then = (
                self._last_plan if self._last_plan is not None else (view.tcp_m, self.path.end_m)
            )
            expected = tcp_seen + self.belief @ (self.path.end_m - hand_then)
        else:
            expected = tcp_seen
        robot_delta = target_m - expected
        hand_delta = np.linalg.solve(self.belief, robot_delta)
        reach = self._reachable_fraction(hand_delta)
        if reach < 1.0:  # the stylus would leave its workspace: as far as it goes, then index
            if reach * np.linalg.norm(robot_delta) < 0.01:
                self._index(t_s)
                return
            robot_delta, hand_delta = reach * robot_delta, reach * hand_delta
            target_m = expected + robot_delta
        hand_delta = hand_delta + self._motor_noise(hand_delta)
        tolerance = min(step.tolerance_m)
        distance = float(np.linalg.norm(robot_delta))
        duration = p.fitts_a_s + p.fitts_b_s_per_bit * np.log2(distance / (2 * tolerance) + 1.0)
        start = max(t_s, self.path.busy_until_s if not via else t_s)
        kind = "via" if via else ("correction" if self._step_strokes else "primary")
        self._step_strokes += 1
        self.path.strokes.append(
            Submovement(start, float(duration), hand_delta, yaw_error, kind, target_m)
        )
        if not via:
            self._last_plan = (expected, self.path.end_m - hand_delta)
        self._wait_until_s = start + (duration * (1.0 - p.via_overlap) if via else 0.0)

    def _reachable_fraction(self, hand_delta: np.ndarray, margin_m: float = 0.005) -> float:
        """The largest fraction of ``hand_delta`` from the hand's planned end that stays inside
        its workspace (1: all of it)."""
        end = self.path.end_m
        if self.hand.in_workspace(end + hand_delta, margin_m):
            return 1.0
        lo, hi = 0.0, 1.0
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            lo, hi = (
                (mid, hi) if self.hand.in_workspace(end + mid * hand_delta, margin_m) else (lo, mid)
            )
        return lo

    def _motor_noise(self, hand_delta: np.ndarray) -> np.ndarray:
        p = self.params
        length = float(np.linalg.norm(hand_delta))
        noise = self.rng.normal(0.0, self.hand.floor_m, 3)
        if length > 0:
            along = hand_delta / length
            across = self.rng.normal(0.0, p.endpoint_sd_across * length, 3)
            across -= across.dot(along) * along
            noise += along * self.rng.normal(0.0, p.endpoint_sd_along * length) + across
        return noise

    def _learn(self, tcp_seen: np.ndarray) -> None:
        """After a reach: move the believed gain and turn towards those of the displacement the
        robot was seen to make (a reach too short to tell,
        under 2 cm at the robot, teaches nothing)."""
        if self._last_plan is None:
            return
        tcp_before, hand_before = self._last_plan
        self._last_plan = None
        hand_delta = self.path.end_m - hand_before
        seen_delta = tcp_seen - tcp_before
        if np.linalg.norm(hand_delta) * self.hand.scale < 0.02:
            return
        rate = self.params.belief_learning_rate
        seen_gain = np.linalg.norm(seen_delta) / np.linalg.norm(hand_delta)
        self.gain += rate * (np.clip(seen_gain / self.hand.scale, 0.5, 2.0) - self.gain)
        if np.hypot(*hand_delta[:2]) * self.hand.scale > 0.02 and np.hypot(*seen_delta[:2]) > 0.01:
            turn = np.arctan2(seen_delta[1], seen_delta[0]) - np.arctan2(
                hand_delta[1], hand_delta[0]
            )
            turn = (turn + np.pi) % (2 * np.pi) - np.pi
            self.turn_rad += rate * (np.clip(turn, -0.5, 0.5) - self.turn_rad)

    @property
    def belief(self) -> np.ndarray:
        """The believed hand -> robot displacement map:
        nominal scale x gain x turn about the vertical."""
        c, s = np.cos(self.turn_rad), np.sin(self.turn_rad)
        return self.hand.scale * self.gain * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def _grip(self, t_s: float, squeeze: bool, view: View) -> None:
        p = self.params
        if self._squeezing != squeeze:  # decide, and react
            at = t_s + float(self.rng.uniform(*p.reaction_s))
            self.path.grip_changes.append((at, squeeze))
            self._squeezing = squeeze
            self._grip_since_s = at
            self._wait_until_s = at
            if squeeze:
                self.grasp_attempts += 1
            return
        # wait to see the fingers closed on the cube (or open), or give up waiting
        edge = getattr(getattr(self.scene, "cube", None), "edge_m", CUBE_EDGE_M)
        seen_t = t_s - self.delay_s
        done = (
            (view.gripper_width_m < edge + 0.005)
            if squeeze
            else (view.gripper_width_m > edge + 0.015)
        )
        if (seen_t > self._grip_since_s and done) or t_s - self._grip_since_s > p.grip_wait_s:
            self._last_plan = None
            self._advance()

    def _check_lifted(self, t_s: float, view: View) -> None:
        self._learn(self._perceive(view.tcp_m, absolute=True))
        cube_above_table = self._perceive(view.cube_m)[2] - TABLE_TOP_Z_M - 0.5 * CUBE_EDGE_M
        lifted = (
            cube_above_table > 0.03
            and np.linalg.norm(self._perceive(view.cube_m - view.tcp_m)) < 0.05
        )
        if lifted:
            self._advance()
            return
        # a missed grasp: let go and start the grasp again from above the cube
        self.steps[self.step_index : self.step_index + 1] = [Step("relax")] + _grasp_steps(
            self.params
        )

    def _index(self, t_s: float) -> None:
        """Open the clutch, bring the stylus back to the workspace's centre, close it."""
        p = self.params
        self.indexings += 1
        start = max(t_s, self.path.busy_until_s)
        open_at = start + float(self.rng.uniform(*p.reaction_s))
        back = -self.path.end_m
        distance = float(np.linalg.norm(back))
        duration = p.fitts_a_s + p.fitts_b_s_per_bit * np.log2(distance / 0.01 + 1.0)
        self.path.clutch.append((open_at, False))
        self.path.strokes.append(
            Submovement(
                open_at + 0.05, float(duration), back + self._motor_noise(back), 0.0, "index"
            )
        )
        close_at = open_at + 0.05 + duration + float(self.rng.uniform(*p.reaction_s))
        self.path.clutch.append((close_at, True))
        self._last_plan = None
        self._wait_until_s = close_at + self.delay_s

"""The whole control tick (services/robot/core.py) on real MuJoCo physics and Pinocchio.

Every safety behaviour is triggered on purpose; the TCP positions are measured in MuJoCo, and no
joint ever leaves its limits in any of these runs.
"""

import mujoco
import numpy as np
import pytest

from common import panda
from schemas.messages import CommandKind, RobotStatus, RobotTarget
from services.robot.core import RobotCore
from services.robot.params import CONTROL_PERIOD_S, RobotParams

DT = CONTROL_PERIOD_S
#: Largest measured TCP displacement per tick at the 1 m/s speed limit: the commanded pose never
#: moves more than 1 mm per tick; the arm's PD tracking overshoots that by up to about 12 %.
MAX_MEASURED_STEP_M = 1.2e-3
LOWER = panda.load_pinocchio_arm().lowerPositionLimit
UPPER = panda.load_pinocchio_arm().upperPositionLimit


class SimRun:
    """A RobotCore on a simulated clock; records measured TCP positions, statuses and κ."""

    def __init__(self, params=None, scene=None, q_arm=None):
        self.core = RobotCore(params or RobotParams(), scene, q_arm)
        self.now = 0.0
        self.seq = 0
        self.tcp = [self.core.sim.tcp_position]
        self.statuses = []
        self.conditions = []
        self.quaternion = tuple(self.core.sim.tcp_quaternion)

    def target(self, position, engaged=True, gripper_closed=False):
        self.seq += 1
        return RobotTarget(
            session="t",
            seq=self.seq,
            source_ts_ns=self.seq,
            position_m=tuple(position),
            quaternion=self.quaternion,
            gripper_closed=gripper_closed,
            engaged=engaged,
        )

    def run(self, seconds, position=None, **target_fields):
        """Tick for ``seconds``; if ``position`` is given, a fresh target arrives every tick."""
        for _ in range(int(round(seconds / DT))):
            if position is not None:
                p = position(self.now) if callable(position) else position
                self.core.receive(self.target(p, **target_fields), self.now)
            self.statuses.append(self.core.tick(self.now))
            self.conditions.append(self.core.last_ik.condition)
            q = self.core.sim.q_arm
            assert np.all((q > LOWER) & (q < UPPER)), f"joint limit exceeded: {q}"
            self.tcp.append(self.core.sim.tcp_position)
            self.now += DT
        return self.core.status

    @property
    def position(self):
        return self.tcp[-1]

    def max_step_since(self, index, until=None):
        tcp = np.array(self.tcp[index:until])
        return float(np.linalg.norm(np.diff(tcp, axis=0), axis=1).max())


def test_pd_with_gravity_compensation_holds_the_arm_still_at_home():
    run = SimRun()
    start_q = run.core.sim.q_arm.copy()
    assert run.run(2.0) is RobotStatus.NOT_ENGAGED
    assert np.abs(run.core.sim.q_arm - start_q).max() < 1e-5
    assert np.linalg.norm(run.position - run.tcp[0]) < 1e-5
    assert np.abs(run.core.sim.dq_arm).max() < 1e-4
    # the gravity torques are real, not zero: without them the PD alone would sag
    assert np.abs(run.core.controller.gravity(run.core.sim.q_full)).max() > 10


def test_tcp_reaches_a_target_5cm_away_and_the_gripper_closes():
    run = SimRun()
    goal = run.position + np.array([0.03, -0.03, 0.0283])
    run.run(1.5, goal, gripper_closed=True)
    assert np.linalg.norm(run.position - goal) < 1e-3
    assert run.core.status is RobotStatus.OK
    assert run.core.sim.gripper_width_m < 0.002


def test_startup_guard_no_motion_for_disengaged_targets():
    run = SimRun()
    run.run(0.5, run.position + np.array([0.1, 0.0, 0.0]), engaged=False)
    assert set(run.statuses) == {RobotStatus.NOT_ENGAGED}
    assert np.linalg.norm(run.position - run.tcp[0]) < 1e-5


def test_clutch_open_and_reengage_never_jump_more_than_1mm():
    run = SimRun()
    start = run.position.copy()

    def circle(t):  # 0.3 m/s operator motion
        return start + 0.08 * np.array([np.cos(3.75 * t) - 1.0, np.sin(3.75 * t), 0.0])

    run.run(1.0, circle)
    opened = len(run.tcp)
    run.run(0.5, circle, engaged=False)  # clutch open mid-motion: brake, hold
    assert run.core.status is RobotStatus.NOT_ENGAGED
    held = run.position.copy()
    run.run(0.3, circle, engaged=False)
    assert np.linalg.norm(run.position - held) < 1e-4, "must hold while the clutch is open"
    reengaged = len(run.tcp)
    run.run(1.5, circle)  # the operator is elsewhere now: the robot resumes from where it is
    assert run.max_step_since(opened - 20, opened + 20) < 1e-3
    assert run.max_step_since(reengaged - 20, reengaged + 20) < 1e-3
    assert np.linalg.norm(run.tcp[reengaged + 10] - held) < 0.5e-3  # accelerating from rest
    assert run.max_step_since(0) < MAX_MEASURED_STEP_M  # catching up at the speed limit
    assert np.linalg.norm(run.position - circle(run.now)) < 0.02, "following again"


def test_target_outside_the_workspace_box_stops_the_tcp_at_its_edge():
    p = RobotParams()
    run = SimRun(p)
    run.run(2.5, [0.45, 0.0, -0.5])  # under the floor
    assert set(run.statuses) == {RobotStatus.WORKSPACE_LIMIT}
    assert run.position[2] == pytest.approx(p.workspace_min_m[2], abs=1e-3)
    assert min(z for _, _, z in run.tcp) > p.workspace_min_m[2] - 1e-3


def test_stretching_to_a_singularity_slows_then_halts_below_the_halt_threshold():
    p = RobotParams(workspace_min_m=(-2, -2, -2), workspace_max_m=(2, 2, 2))
    run = SimRun(p)
    run.run(3.0, [0.8, 0.0, 0.3])  # out of reach
    assert RobotStatus.SINGULARITY_SLOWDOWN in run.statuses
    assert RobotStatus.SINGULARITY_HALT in run.statuses
    assert max(run.conditions) <= p.singularity_halt_cond
    assert run.max_step_since(0) < MAX_MEASURED_STEP_M
    run.run(2.0, run.tcp[0])  # back towards home: allowed
    assert (
        np.linalg.norm(run.position - run.tcp[0]) < 1e-3
        and run.conditions[-1] < p.singularity_slowdown_cond
    )


def test_stale_targets_bring_the_robot_to_a_smooth_hold():
    p = RobotParams()
    run = SimRun(p)
    start = run.position.copy()
    run.run(0.3, start + np.array([0.0, 0.4, 0.0]))  # moving fast, then the targets stop
    stopped_at = len(run.tcp)
    run.run(p.stale_timeout_s - 0.01)
    assert run.core.status is not RobotStatus.STALE_TARGET
    run.run(0.8)
    assert run.core.status is RobotStatus.STALE_TARGET
    assert np.linalg.norm(run.tcp[-1] - run.tcp[-100]) < 1e-5, "holding"
    assert run.max_step_since(stopped_at - 1) < MAX_MEASURED_STEP_M


def test_estop_holds_and_reset_leaves_the_robot_disengaged():
    run = SimRun()
    start = run.position.copy()
    goal = start + np.array([0.15, 0.0, 0.0])
    run.run(0.15, goal)
    run.core.command(CommandKind.ESTOP)
    estopped_at = run.position.copy()
    run.run(0.5, goal)
    assert set(run.statuses[-400:]) == {RobotStatus.ESTOP}
    assert np.linalg.norm(run.position - estopped_at) < 0.01, "stops within 1 cm"
    held = run.position.copy()
    run.run(0.3, goal)
    assert np.linalg.norm(run.position - held) < 1e-4
    run.core.command(CommandKind.RESET)
    run.run(0.3, goal)
    assert run.core.status is RobotStatus.NOT_ENGAGED and np.linalg.norm(run.position - held) < 5e-4
    run.run(0.05, goal, engaged=False)
    run.run(1.0, goal)
    assert np.linalg.norm(run.position - goal) < 1e-3


def test_gripper_squeezes_an_object_with_bounded_force():
    def post(spec):  # a fixed 4 cm wide block between the open fingers at home
        spec.worldbody.add_geom(
            name="post",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.01, 0.02, 0.01],
            pos=panda.joint_polyline(panda.HOME_Q)[-1],
        )

    for limit in (20.0, 70.0):
        run = SimRun(RobotParams(gripper_force_limit_n=limit), scene=post)
        hold = run.position.copy()
        run.run(1.2, hold, gripper_closed=True)
        sim = run.core.sim
        assert 0.035 < sim.gripper_width_m < 0.04, "stopped by the block"
        assert sim.gripper_force_n == pytest.approx(-limit, rel=1e-6)
        forces = np.zeros(6)
        squeeze = 0.0
        for i in range(sim.data.ncon):
            mujoco.mj_contactForce(sim.model, sim.data, i, forces)
            squeeze += abs(forces[0])
        assert squeeze / 2 == pytest.approx(limit, rel=0.05)  # both fingers press with the limit

"""IK, time scaling and reach checks on the arm-only model."""

import dataclasses

import numpy as np
import pytest

from cell.config import BinConfig, BinsConfig, CellConfig, MotionConfig
from cell.robot.motion import ArmIK, IKFailure, TcpPose, time_scale
from cell.scene.compose import compile_model, compose
from cell.robot.reach import _avoid_pairs
from cell.sim import Cell
from policy.errors import InputError


@pytest.fixture(scope="module")
def ik():
    cfg = CellConfig()
    arena, names = compose(cfg, None)
    model = compile_model(arena, names)
    return ArmIK(model, names.tcp_site, cfg.motion, _avoid_pairs(model, names)), np.array(cfg.robot.home_qpos)


def _packing_seed(solver, home):
    cfg = CellConfig()
    return solver.region_seed(home, np.array(cfg.robot.base_pos[:2]), np.array(cfg.bins.packing.center_xy), 1.0)


def test_ik_reaches_a_top_down_pose(ik):
    solver, home = ik
    seed = _packing_seed(solver, home)
    target = TcpPose(np.array([0.1, -0.5, 0.8]), 0.3)
    q = solver.solve(target, seed, seed)
    assert not isinstance(q, IKFailure)
    pos, rot = solver.fk(q)
    assert np.linalg.norm(pos - target.pos) < 1e-3
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=5e-3)  # tool straight down
    assert np.arctan2(rot[1, 0], rot[0, 0]) == pytest.approx(0.3, abs=5e-3)


def test_ik_reports_unreachable_targets(ik):
    solver, home = ik
    result = solver.solve(TcpPose(np.array([1.8, 0.0, 0.8]), 0.0), home, home)
    assert isinstance(result, IKFailure) and result.position_error > 0.5
    assert "unreachable" in result.message()


def test_cartesian_line_stays_straight(ik):
    solver, home = ik
    seed = _packing_seed(solver, home)
    start, end = TcpPose(np.array([0.0, -0.55, 1.0]), 0.0), TcpPose(np.array([0.0, -0.55, 0.75]), 0.0)
    q0 = solver.solve(start, seed, seed)
    path = solver.line(q0, start, end, seed)
    assert not isinstance(path, IKFailure)
    for q in path:
        pos, _ = solver.fk(q)
        assert np.linalg.norm(pos[:2] - [0.0, -0.55]) < 1.5e-3


def test_time_scaling_respects_limits():
    cfg = MotionConfig()
    dt = 0.004
    start, end = np.zeros(6), np.array([1.0, -0.5, 0.2, 0, 0, 2.0])
    traj = time_scale([start, end], dt, cfg)
    np.testing.assert_allclose(traj.q[-1], end, atol=1e-12)
    vel = np.diff(np.vstack([start, traj.q]), axis=0) / dt
    acc = np.diff(np.vstack([np.zeros(6), vel]), axis=0) / dt
    assert np.abs(vel).max() <= cfg.max_joint_speed * 1.001
    assert np.abs(acc).max() <= cfg.max_joint_accel * 1.05
    assert np.abs(traj.qd).max() <= cfg.max_joint_speed * 1.001
    # the slowest joint (wrist 3: 2 rad) needs at least 2 / max speed seconds
    assert traj.duration_steps * dt >= 2.0 / cfg.max_joint_speed
    # a dense straight segment of 0.3 m TCP length at 0.1 m/s takes at least 3 s
    line = list(np.linspace(0, 0.1, 31)[:, None] * np.ones(6))
    slow = time_scale(line, dt, cfg, tcp_length=0.3, tcp_speed=0.1)
    assert slow.duration_steps * dt >= 3.0
    np.testing.assert_allclose(slow.q[-1], line[-1], atol=1e-12)


def test_a_line_whose_joint_steps_jump_near_a_singularity_keeps_the_joints_speed_smooth():
    """Seed 8's lift, e-commerce (docs/big-boxes.md): 30 TCP centimetres at 0.02 rad of the
    elbow each, then one at 0.14 rad (the arm stretching straight). Timed per waypoint, the
    elbow's reference speed stepped five-fold at that waypoint, and the velocity feed-forward
    jerked the held box at 50 N; timed by the joints' travel it changes by no more than the
    acceleration limit allows, and the TCP still keeps below its speed."""
    cfg, dt = MotionConfig(), 0.004
    steps = [0.02] * 30 + [0.14]
    line = [np.array([0.0, 0.0, e, 0, 0, 0]) for e in np.concatenate([[0.0], np.cumsum(steps)])]
    traj = time_scale(line, dt, cfg, tcp_length=0.31, tcp_speed=0.1)
    np.testing.assert_allclose(traj.q[-1], line[-1], atol=1e-12)
    ref_speed = traj.qd[:, 2]
    assert np.abs(np.diff(ref_speed)).max() <= cfg.max_joint_accel * dt * 1.001
    assert np.abs(ref_speed).max() <= cfg.max_joint_speed * 1.001
    tcp = np.concatenate([[0.0], np.full(31, 0.01)])  # m of TCP per waypoint
    tcp_at = np.interp(traj.q[:, 2], np.concatenate([[0.0], np.cumsum(steps)]), np.cumsum(tcp))
    assert np.diff(np.concatenate([[0.0], tcp_at])).max() / dt <= 0.1 * 1.001
    # a path whose steps do not jump is timed per waypoint, as before
    even = time_scale(line[:31], dt, cfg, tcp_length=0.3, tcp_speed=0.1)
    assert abs(even.duration_steps * dt - 3.0) < 0.2
    # and so is one that stands still (no step to time by)
    still = time_scale([line[0]] * 4, dt, cfg, tcp_length=0.03, tcp_speed=0.1)
    np.testing.assert_allclose(still.q[-1], line[0], atol=1e-12)


def test_unreachable_bin_placement_is_input_error():
    far = dataclasses.replace(BinsConfig(), packing=BinConfig(center_xy=(0.0, -1.2), inner_size=(0.56, 0.365, 0.21)))
    with pytest.raises(InputError, match="unreachable"):
        Cell(dataclasses.replace(CellConfig(), bins=far), seed=0)

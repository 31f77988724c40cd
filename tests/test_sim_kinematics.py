"""Arm kinematics: FK at the zero pose, IK convergence, rotation conventions."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from steerlab.sim.kinematics import (
    DOWN,
    ArmKinematics,
    euler_to_mat,
    mat_to_euler,
    tool_mat,
    tool_rpy,
)


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics()


def test_fk_at_zero_pose_matches_published_ee_within_1mm(kin):
    pos, mat = kin.fk(np.zeros(6))
    assert np.linalg.norm(pos - [0.458325, 0.0, 0.36065]) < 1e-3
    assert np.allclose(mat, np.eye(3), atol=1e-9)  # tool axes = base axes at zero pose


@pytest.mark.parametrize(
    "target,rpy",
    [
        ((0.30, 0.00, 0.15), (0, 0, 0)),
        ((0.42, 0.20, 0.02), (0, 0, 1.2)),
        ((0.20, -0.15, 0.02), (0.1, -0.1, -1.0)),
    ],
)
def test_ik_converges_to_reachable_targets(kin, target, rpy):
    q, err = kin.solve(target, tool_mat(rpy), np.array([0.0, 0.02, 0.18, 0.0, 1.37, 0.0]))
    assert err < 1e-3
    pos, mat = kin.fk(q)
    assert np.linalg.norm(pos - target) < 1e-3
    assert np.allclose(tool_rpy(mat), rpy, atol=2e-3)
    assert np.all(q >= kin.lower) and np.all(q <= kin.upper)


def test_ik_start_pose_is_close_to_simplerenv_init(kin):
    q, _ = kin.solve((0.30, 0.0, 0.15), tool_mat((0, 0, 0)), np.zeros(6))
    assert np.allclose(q, [0.0, 0.022, 0.183, 0.0, 1.366, 0.0], atol=0.02)


def test_unreachable_target_reports_error_and_respects_limits(kin):
    q, err = kin.solve((1.5, 0.0, 0.2), tool_mat((0, 0, 0)), np.zeros(6))
    assert err > 0.5
    assert np.all(q >= kin.lower - 1e-12) and np.all(q <= kin.upper + 1e-12)


def test_euler_round_trip_and_down_convention():
    rng = np.random.default_rng(0)
    for rpy in rng.uniform(-1.2, 1.2, size=(20, 3)):
        assert np.allclose(mat_to_euler(euler_to_mat(rpy)), rpy, atol=1e-9)
    assert np.allclose(tool_mat((0, 0, 0)), DOWN)
    assert np.allclose(tool_mat((0, 0, 0))[:, 0], [0, 0, -1])  # tool x axis points down
    # yaw rotates about base z: the closing axis (tool y) turns toward -x for +yaw
    assert np.allclose(tool_mat((0, 0, np.pi / 2))[:, 1], [-1, 0, 0], atol=1e-12)

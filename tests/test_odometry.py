import math

import numpy as np
import pytest

from silog.converters.wod.odometry import OdometryIntegrator, Pose2D, relative_motion
from silog.logformat.trajectory import TrajectoryStates


def _past_in_ego_frame(pose_at, t: float) -> TrajectoryStates:
    x0, y0, yaw0 = pose_at(t)
    xs, ys = [], []
    for k in range(16):
        x, y, _ = pose_at(t - (15 - k) * 0.25)
        dx, dy = x - x0, y - y0
        xs.append(math.cos(yaw0) * dx + math.sin(yaw0) * dy)
        ys.append(-math.sin(yaw0) * dx + math.cos(yaw0) * dy)
    return TrajectoryStates(pos_x=xs, pos_y=ys)


def _circle(t: float) -> tuple[float, float, float]:
    radius, speed = 25.0, 7.0
    yaw = speed * t / radius
    return radius * math.sin(yaw), radius * (1 - math.cos(yaw)), yaw


def _reversing(t: float) -> tuple[float, float, float]:
    return -2.0 * t, 0.0, 0.0


def _standing(t: float) -> tuple[float, float, float]:
    return 0.0, 0.0, 0.0


@pytest.mark.parametrize("trajectory", [_circle, _reversing, _standing])
def test_integrated_poses_follow_the_true_path(trajectory) -> None:
    odometry = OdometryIntegrator()
    for index in range(60):
        pose = odometry.update(index, _past_in_ego_frame(trajectory, index * 0.1))
    x, y, yaw = trajectory(5.9)
    x0, y0, yaw0 = trajectory(0.0)
    truth = Pose2D(x0, y0, yaw0).inverse().compose(Pose2D(x, y, yaw))
    assert math.hypot(pose.x - truth.x, pose.y - truth.y) < 0.1
    assert abs(pose.yaw - truth.yaw) < 0.01
    assert odometry.breaks == 0


def test_gap_longer_than_the_history_holds_the_pose() -> None:
    odometry = OdometryIntegrator()
    first = odometry.update(0, _past_in_ego_frame(_circle, 0.0))
    held = odometry.update(50, _past_in_ego_frame(_circle, 5.0))
    assert held == first and odometry.breaks == 1
    assert (
        relative_motion(TrajectoryStates(pos_x=[0.0]), TrajectoryStates(pos_x=[0.0]), 0.1) is None
    )


def test_pose_algebra() -> None:
    a = Pose2D(1.0, 2.0, 0.7)
    identity = a.compose(a.inverse())
    assert np.allclose([identity.x, identity.y, identity.yaw], 0.0, atol=1e-12)

"""The ROS 2 node's logic on synthetic messages (SimpleNamespace stands in for rclpy types)."""

import math
import pathlib
import sys
from types import SimpleNamespace as NS

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import cuniform  # noqa: E402
from cuniform_ros import control  # noqa: E402


def quat(yaw):
    return NS(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def odom(x, y, yaw):
    return NS(pose=NS(pose=NS(position=NS(x=x, y=y, z=0.0), orientation=quat(yaw))))


def goal(x, y, yaw):
    return NS(pose=NS(position=NS(x=x, y=y, z=0.0), orientation=quat(yaw)))


def grid_msg(values, w, h, res, ox, oy, yaw=0.0):
    origin = NS(position=NS(x=ox, y=oy, z=0.0), orientation=quat(yaw))
    return NS(info=NS(width=w, height=h, resolution=res, origin=origin), data=list(values))


def circles_grid(circles, w, h, res, ox, oy):
    """A Nav2-like OccupancyGrid: lethal (100) in the circles, an inflated band of 50 round them."""
    xs = ox + (np.arange(w) + 0.5) * res
    ys = oy + (np.arange(h) + 0.5) * res
    X, Y = np.meshgrid(xs, ys)
    v = np.zeros((h, w), dtype=np.int8)
    for cx, cy, r in circles:
        d = np.hypot(X - cx, Y - cy) - r
        v[(d > 0) & (d < 0.2)] = np.maximum(v[(d > 0) & (d < 0.2)], 50)
        v[d <= 0] = 100
    return v.ravel()


def test_quaternion_and_odometry():
    for yaw in (-3.0, -1.0, 0.0, 0.5, 3.1):
        assert control.yaw_from_quaternion(quat(yaw)) == pytest.approx(yaw)
    s = control.state_from_odometry(odom(1.0, 2.0, math.pi / 2), rear_axle_offset=0.1)
    np.testing.assert_allclose(s, [1.0, 1.9, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(control.pose_from_pose_stamped(goal(3, 4, 0.2)), [3, 4, 0.2])


def test_occupancy_mapping_is_explicit():
    vals = [0, 1, 50, 98, 99, 100, -1, 0]
    occ, origin, res = control.occupancy_from_grid(grid_msg(vals, 4, 2, 0.1, -1.0, 2.0))
    assert occ.shape == (2, 4) and occ.dtype == bool and origin == (-1.0, 2.0) and res == 0.1
    assert occ.ravel().tolist() == [False, False, False, False, True, True, True, False]
    occ, _, _ = control.occupancy_from_grid(grid_msg(vals, 4, 2, 0.1, 0, 0), lethal_threshold=50, unknown_occupied=False)
    assert occ.ravel().tolist() == [False, False, True, True, True, True, False, False]
    raw = np.array([0, 1, 128, 252, 253, 254, 255], dtype=np.uint8)
    assert control.occupancy_from_nav2_costs(raw).tolist() == [False, False, False, False, True, True, True]
    assert control.grid_values_from_nav2_costs(raw).tolist() == [0, 1, 50, 98, 99, 100, -1]
    # costmap_2d's translation then the grid mapping gives the raw mapping.
    occ2, _, _ = control.occupancy_from_grid(grid_msg(control.grid_values_from_nav2_costs(raw), 7, 1, 0.1, 0, 0))
    assert occ2.ravel().tolist() == control.occupancy_from_nav2_costs(raw).tolist()
    with pytest.raises(TypeError):
        control.occupancy_from_nav2_costs(raw.astype(np.int32))


def test_bad_grids_are_errors():
    with pytest.raises(ValueError, match="rotated"):
        control.occupancy_from_grid(grid_msg([0] * 4, 2, 2, 0.1, 0, 0, yaw=0.3))
    with pytest.raises(ValueError, match="3 costmap values for a 2 x 2 grid"):
        control.occupancy_from_grid(grid_msg([0] * 3, 2, 2, 0.1, 0, 0))


def test_drive_conversion():
    d = control.to_drive(np.array([0.2]), 1.0, 0.324, "optimal")
    assert d.steering_angle == 0.2 and d.speed == 1.0
    assert d.angular_z == pytest.approx(math.tan(0.2) / 0.324) and d.linear_x == 1.0


def test_loop_drives_to_the_goal_on_synthetic_messages():
    car = cuniform.Vehicle.builtin("ks-coarse")
    bank = cuniform.Bank.uniform(car, 1000, seed=2)
    ctl = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=300, cu_samples=300)
    loop = control.ControlLoop(ctl, wheelbase=0.324, robot_radius=0.25, inflation_radius=0.5)
    assert loop.tick() is control.STOP  # nothing received yet
    obstacles = [(2.0, 0.2, 0.35)]
    w, h, res, ox, oy = 200, 160, 0.05, -2.0, -4.0
    loop.on_costmap(grid_msg(circles_grid(obstacles, w, h, res, ox, oy), w, h, res, ox, oy))
    loop.on_goal(goal(4.5, 0.0, 0.0))
    state = np.zeros(3)
    for _ in range(120):
        loop.on_odometry(odom(*state))
        d = loop.tick()
        if d is control.STOP:
            break
        assert d.status == "optimal" and d.speed == pytest.approx(1.0)
        state = ctl.plant_step(state, [d.steering_angle], 0.1)
        assert math.hypot(state[0] - 2.0, state[1] - 0.2) > 0.35
    assert loop.reached()
    assert loop.tick() is control.STOP


def test_node_file_compiles():
    src = (pathlib.Path(__file__).resolve().parents[1] / "cuniform_ros" / "node.py").read_text()
    compile(src, "node.py", "exec")

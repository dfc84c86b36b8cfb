"""Message conversion and control-loop logic of the cuniform ROS 2 node, in plain Python.

Nothing here imports rclpy: messages are read by attribute (``msg.pose.pose.position.x``), so
the functions take real ROS 2 messages on a robot and dataclasses or ``SimpleNamespace`` in
tests. The node (``node.py``) only wires subscriptions and publishers to :class:`ControlLoop`.

Costmap values (``nav_msgs/OccupancyGrid.data``, int8): Nav2's costmap_2d publishes its 0-255
cell costs translated to 0-100 and -1 (``free 0 -> 0``, ``1..252 -> 1..98``, ``inscribed 253 ->
99``, ``lethal 254 -> 100``, ``no information 255 -> -1``). :func:`occupancy_from_grid` treats
a cell as occupied from ``lethal_threshold`` (default 99: inscribed or lethal) and unknown
cells as ``unknown_occupied``; :func:`occupancy_from_nav2_costs` does the same on raw 0-255
costmap_2d values (default threshold 253). cuniform then inflates the occupancy itself
(``robot_radius``, ``inflation_radius``), so Nav2's own inflation band is not double-counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Tuple

import numpy as np

NAV2_INSCRIBED = 253
NAV2_LETHAL = 254
NAV2_UNKNOWN = 255
GRID_INSCRIBED = 99
GRID_UNKNOWN = -1


def yaw_from_quaternion(q: Any) -> float:
    """Heading (rad) of a ``geometry_msgs/Quaternion`` (rotation about z)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def state_from_odometry(msg: Any, rear_axle_offset: float = 0.0) -> np.ndarray:
    """``nav_msgs/Odometry`` -> (x, y, heading). cuniform's bicycle state is the rear axle;
    ``rear_axle_offset`` (m) moves the odometry frame back along the heading to it."""
    p = msg.pose.pose.position
    yaw = yaw_from_quaternion(msg.pose.pose.orientation)
    return np.array([p.x - rear_axle_offset * math.cos(yaw), p.y - rear_axle_offset * math.sin(yaw), yaw])


def pose_from_pose_stamped(msg: Any) -> np.ndarray:
    """``geometry_msgs/PoseStamped`` -> (x, y, heading)."""
    p = msg.pose.position
    return np.array([p.x, p.y, yaw_from_quaternion(msg.pose.orientation)])


def _grid_frame(msg: Any) -> Tuple[int, int, float, Tuple[float, float]]:
    info = msg.info
    w, h, res = int(info.width), int(info.height), float(info.resolution)
    o = info.origin
    if abs(yaw_from_quaternion(o.orientation)) > 1e-6:
        raise ValueError("costmap origin is rotated: only axis-aligned grids are supported")
    if len(msg.data) != w * h:
        raise ValueError(f"{len(msg.data)} costmap values for a {w} x {h} grid")
    return w, h, res, (float(o.position.x), float(o.position.y))


def occupancy_from_grid(
    msg: Any, lethal_threshold: int = GRID_INSCRIBED, unknown_occupied: bool = True
) -> Tuple[np.ndarray, Tuple[float, float], float]:
    """``nav_msgs/OccupancyGrid`` (0-100, -1 unknown) -> (bool grid rows = y, origin, resolution)."""
    w, h, res, origin = _grid_frame(msg)
    v = np.asarray(msg.data, dtype=np.int16).reshape(h, w)
    occ = np.where(v == GRID_UNKNOWN, unknown_occupied, v >= lethal_threshold)
    return occ.astype(bool), origin, res


def occupancy_from_nav2_costs(
    costs: np.ndarray, lethal_threshold: int = NAV2_INSCRIBED, unknown_occupied: bool = True
) -> np.ndarray:
    """Raw costmap_2d values (uint8 0-255, 255 unknown) -> bool occupancy."""
    c = np.asarray(costs)
    if c.dtype != np.uint8:
        raise TypeError(f"Nav2 costs must be uint8, got {c.dtype}")
    return np.where(c == NAV2_UNKNOWN, unknown_occupied, c >= lethal_threshold).astype(bool)


def grid_values_from_nav2_costs(costs: np.ndarray) -> np.ndarray:
    """costmap_2d's own translation of 0-255 costs to OccupancyGrid 0-100 / -1 values."""
    c = np.asarray(costs, dtype=np.int32)
    out = np.rint(1 + 97 * (c - 1) / 251.0).astype(np.int32)
    out[c == 0] = 0
    out[c == NAV2_INSCRIBED] = 99
    out[c == NAV2_LETHAL] = 100
    out[c == NAV2_UNKNOWN] = -1
    return out.astype(np.int8)


@dataclass
class Drive:
    """One command: steering angle (rad) and speed (m/s); ``twist`` fields for diff-drive."""

    steering_angle: float
    speed: float
    linear_x: float
    angular_z: float
    status: str


def to_drive(u: np.ndarray, speed: float, wheelbase: float, status: str) -> Drive:
    """cuniform control -> Ackermann (steering, speed) and the equivalent Twist
    (``angular.z = v tan(delta) / L``)."""
    delta = float(u[0])
    return Drive(delta, float(speed), float(speed), float(speed) * math.tan(delta) / wheelbase, status)


STOP = Drive(0.0, 0.0, 0.0, 0.0, "stopped")


class ControlLoop:
    """State of the node between callbacks; ``tick`` is called at the control rate.

    Publishes nothing by itself: ``tick`` returns the :class:`Drive` to publish, ``STOP`` until
    odometry, a costmap and a goal have arrived, when the goal is reached, or when the
    controller reports no feasible sample and ``stop_when_infeasible`` is set.
    """

    def __init__(
        self,
        controller: Any,
        wheelbase: float,
        goal_tolerance: float = 0.4,
        lethal_threshold: int = GRID_INSCRIBED,
        unknown_occupied: bool = True,
        robot_radius: float = 0.2,
        inflation_radius: float = 0.3,
        rear_axle_offset: float = 0.0,
        stop_when_infeasible: bool = True,
    ) -> None:
        self.ctl = controller
        self.wheelbase = wheelbase
        self.goal_tolerance = goal_tolerance
        self.lethal_threshold = lethal_threshold
        self.unknown_occupied = unknown_occupied
        self.robot_radius = robot_radius
        self.inflation_radius = inflation_radius
        self.rear_axle_offset = rear_axle_offset
        self.stop_when_infeasible = stop_when_infeasible
        self.state: Optional[np.ndarray] = None
        self.goal: Optional[np.ndarray] = None
        self.has_map = False

    def on_odometry(self, msg: Any) -> None:
        self.state = state_from_odometry(msg, self.rear_axle_offset)

    def on_costmap(self, msg: Any) -> None:
        occ, origin, res = occupancy_from_grid(msg, self.lethal_threshold, self.unknown_occupied)
        self.ctl.set_costmap(occ, origin, res, robot_radius=self.robot_radius,
                             inflation_radius=self.inflation_radius, outside_cost=0.0)
        self.has_map = True

    def on_goal(self, msg: Any) -> None:
        self.goal = pose_from_pose_stamped(msg)
        self.ctl.set_goal(self.goal)

    def reached(self) -> bool:
        return (self.state is not None and self.goal is not None
                and math.hypot(self.state[0] - self.goal[0], self.state[1] - self.goal[1]) < self.goal_tolerance)

    def tick(self) -> Drive:
        if self.state is None or self.goal is None or not self.has_map or self.reached():
            return STOP
        u = self.ctl.command(self.state)
        status = self.ctl.status
        if status != "optimal" and self.stop_when_infeasible:
            return Drive(0.0, 0.0, 0.0, 0.0, status)
        return to_drive(u, self.ctl.speed, self.wheelbase, status)

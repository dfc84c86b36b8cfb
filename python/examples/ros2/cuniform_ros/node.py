"""rclpy node: odometry + nav_msgs/OccupancyGrid costmap + goal pose in, a drive command out.

NOT RUN HERE: no ROS 2 distribution installs on the machines this project is built on, so this
file is only byte-compiled by the tests; the logic it calls (``control.py``) is tested.

    ros2 run ... or: python3 -m cuniform_ros.node --ros-args -p vehicle:=car.toml \
        -p bank:=prep/bank.cuntraj -p controller:=cu_mppi -p output:=ackermann
"""

import rclpy
from ackermann_msgs.msg import AckermannDriveStamped
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node

import cuniform

from .control import ControlLoop


class CuniformNode(Node):
    def __init__(self):
        super().__init__("cuniform_controller")
        p = {
            "vehicle": "", "bank": "", "controller": "cu_mppi", "controller_config": "",
            "wheelbase": 0.324, "rate_hz": 10.0, "output": "ackermann", "goal_tolerance": 0.4,
            "robot_radius": 0.2, "inflation_radius": 0.3, "lethal_threshold": 99,
            "odom_topic": "odom", "costmap_topic": "local_costmap/costmap", "goal_topic": "goal_pose",
            "drive_topic": "drive", "cmd_vel_topic": "cmd_vel",
        }
        for k, v in p.items():
            self.declare_parameter(k, v)
        g = lambda k: self.get_parameter(k).value  # noqa: E731
        vehicle = cuniform.Vehicle.from_toml(g("vehicle")) if g("vehicle") else None
        bank = cuniform.Bank.load(g("bank")) if g("bank") else None
        ctl = cuniform.Controller(g("controller"), config=g("controller_config") or None,
                                  vehicle=vehicle, bank=bank)
        self.loop = ControlLoop(ctl, g("wheelbase"), g("goal_tolerance"), g("lethal_threshold"),
                                robot_radius=g("robot_radius"), inflation_radius=g("inflation_radius"))
        self.create_subscription(Odometry, g("odom_topic"), self.loop.on_odometry, 10)
        self.create_subscription(OccupancyGrid, g("costmap_topic"), self.loop.on_costmap, 1)
        self.create_subscription(PoseStamped, g("goal_topic"), self.loop.on_goal, 1)
        self.ackermann = g("output") == "ackermann"
        if self.ackermann:
            self.pub = self.create_publisher(AckermannDriveStamped, g("drive_topic"), 1)
        else:
            self.pub = self.create_publisher(Twist, g("cmd_vel_topic"), 1)
        self.create_timer(1.0 / g("rate_hz"), self.tick)

    def tick(self):
        try:
            d = self.loop.tick()
        except ValueError as e:  # the library's message, e.g. a costmap it cannot use
            self.get_logger().error(str(e))
            return
        if self.ackermann:
            m = AckermannDriveStamped()
            m.header.stamp = self.get_clock().now().to_msg()
            m.drive.steering_angle = d.steering_angle
            m.drive.speed = d.speed
        else:
            m = Twist()
            m.linear.x = d.linear_x
            m.angular.z = d.angular_z
        self.pub.publish(m)


def main():
    rclpy.init()
    node = CuniformNode()
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()

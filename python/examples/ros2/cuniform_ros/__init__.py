"""ROS 2 glue for cuniform: message conversion and the control loop (no rclpy import here)."""

"""ROS 2 nodes of rover_slip_loc: thin rclpy adapters around the pure-Python core."""

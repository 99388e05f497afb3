"""ROS 2 adapters (rclpy and messages): message builders, the node main idiom, and the slip_estimator, bag_recorder and bag_player nodes."""

"""rover_sim: scenarios, controllers, sensor models and the simulator of the rover (ground truth)."""

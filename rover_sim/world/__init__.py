"""The simulated world (ground truth): scenarios, controllers, the runner, sensor models, traverses, terrain worlds and their truth, orbital maps."""

"""The applications: the simulator node, the demo pipeline, evaluate and model_demo."""

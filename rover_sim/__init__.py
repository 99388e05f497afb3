"""rover_sim: the simulated rover (ground truth) in ``world``, the studies on it in ``studies``, the executables in ``apps``; imports point down apps -> studies -> world -> rover_slip_loc."""

"""Command-line tools of rover_slip_loc."""

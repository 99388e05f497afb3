"""Console script ``simulator``: :mod:`rover_sim.apps.simulator_node`'s main, Ctrl-C at any moment (imports included) ending it quietly (:mod:`rover_slip_loc.ros.entry`)."""
from __future__ import annotations

from rover_slip_loc.ros.entry import node_entry

main, __getattr__ = node_entry("rover_sim.apps.simulator_node")

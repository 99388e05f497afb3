"""The physics core, the estimators and the offline tools import no rclpy (only node modules do)."""
from __future__ import annotations

import subprocess
import sys

NODE_MODULES = {"rover_slip_loc.nodes", "rover_sim.simulator_node", "rover_sim.demo"}


def test_core_modules_import_without_rclpy():
    code = (
        "import pkgutil, importlib, sys, rover_slip_loc, rover_sim\n"
        f"node_modules = {sorted(NODE_MODULES)!r}\n"
        "names = [m.name for pkg in (rover_slip_loc, rover_sim) for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.')]\n"
        "core = [n for n in names if not any(n == x or n.startswith(x + '.') for x in node_modules)]\n"
        "for name in core: importlib.import_module(name)\n"
        "print(len(core), 'rclpy' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    count, loaded = result.stdout.split()
    assert int(count) > 20
    assert loaded == "False"

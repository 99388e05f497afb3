"""The layout's import rules: every arrow points down.

* ``physics`` imports only itself and the foundation (``errors``, ``resources``);
* ``maps`` adds ``physics`` (the soil names); ``estimation`` adds ``physics`` and ``maps``;
  ``bags`` only the foundation; ``evaluation`` adds ``physics``, ``maps``, ``estimation`` and
  ``bags``; ``cli`` adds ``physics``;
* none of them imports rclpy or a ROS message package (only ``rover_slip_loc.ros`` does);
* nothing under ``rover_slip_loc`` imports ``rover_sim``;
* inside ``rover_sim`` the layers are ``world`` (the simulated world), ``studies`` (on it) and
  ``apps`` (the executables): ``world`` imports neither ``studies`` nor ``apps``, ``studies``
  not ``apps``, every module sits in one of them, and no ``rover_sim`` module imports itself
  round a circle of imports.

Checked twice: statically (every import statement, also the ones inside functions) and by
importing every non-ROS module in a fresh interpreter and looking at ``sys.modules`` (the
``rover_sim`` rules statically only).
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "rover_slip_loc"
SIM = REPO / "rover_sim"
SIM_LAYERS = ("world", "studies", "apps")
"""rover_sim's subpackages, bottom first: each may import only the ones before it (and itself)."""
FOUNDATION = {"errors", "resources"}
ALLOWED = {
    "physics": FOUNDATION | {"physics"},
    "maps": FOUNDATION | {"physics", "maps"},
    "estimation": FOUNDATION | {"physics", "maps", "estimation"},
    "bags": FOUNDATION | {"bags"},
    "evaluation": FOUNDATION | {"physics", "maps", "estimation", "bags", "evaluation"},
    "cli": FOUNDATION | {"physics", "cli"},
    "ros": FOUNDATION | {"physics", "maps", "estimation", "bags", "ros"},
}
ROS_PACKAGES = {
    "rclpy", "builtin_interfaces", "diagnostic_msgs", "geometry_msgs", "nav_msgs", "rcl_interfaces",
    "rosgraph_msgs", "sensor_msgs", "std_msgs", "tf2_ros", "tf2_msgs",
}


def imported_modules(path: Path) -> set[str]:
    """Absolute module names imported anywhere in ``path`` (relative imports are not used)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import"
            names.add(node.module or "")
    return names


def modules_of(subpackage: str) -> list[Path]:
    return sorted((PACKAGE / subpackage).rglob("*.py"))


def test_every_subpackage_has_a_rule_and_a_one_line_docstring() -> None:
    subpackages = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    assert subpackages == set(ALLOWED)
    for name in subpackages:
        doc = ast.get_docstring(ast.parse((PACKAGE / name / "__init__.py").read_text()))
        assert doc and "\n" not in doc.strip(), f"rover_slip_loc/{name}/__init__.py needs a one-line docstring"


@pytest.mark.parametrize("subpackage", sorted(ALLOWED))
def test_imports_point_down(subpackage: str) -> None:
    wrong = []
    for path in modules_of(subpackage):
        for module in imported_modules(path):
            top, _, rest = module.partition(".")
            if top == "rover_sim":
                wrong.append(f"{path.relative_to(REPO)} imports {module}")
            elif top == "rover_slip_loc" and rest.split(".")[0] not in ALLOWED[subpackage]:
                wrong.append(f"{path.relative_to(REPO)} imports {module}")
            elif subpackage != "ros" and top in ROS_PACKAGES:
                wrong.append(f"{path.relative_to(REPO)} imports {module}")
    assert not wrong, "\n".join(wrong)


def test_foundation_imports_nothing_above_it() -> None:
    for name in FOUNDATION:
        for module in imported_modules(PACKAGE / f"{name}.py"):
            assert module.split(".")[0] not in {"rover_sim", *ROS_PACKAGES}
            assert not module.startswith("rover_slip_loc.") or module.split(".")[1] in FOUNDATION


def test_non_ros_modules_import_without_rclpy_or_messages() -> None:
    """Importing every module outside ``rover_slip_loc.ros`` and the rover_sim nodes loads
    neither rclpy nor a message package, and never rover_sim from rover_slip_loc."""
    code = (
        "import pkgutil, importlib, sys, rover_slip_loc\n"
        "names = [m.name for m in pkgutil.walk_packages(rover_slip_loc.__path__, 'rover_slip_loc.')]\n"
        "core = [n for n in names if not n.startswith('rover_slip_loc.ros')]\n"
        "for name in core: importlib.import_module(name)\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {sorted(ROS_PACKAGES | {'rover_sim'})!r})\n"
        "print(len(core), ','.join(bad) or '-')\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    count, loaded = result.stdout.split()
    assert int(count) > 20
    assert loaded == "-", f"imported: {loaded}"


def sim_module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


SIM_MODULES = {sim_module_name(path): path for path in sorted(SIM.rglob("*.py"))}


def sim_imports(path: Path) -> set[str]:
    """The ``rover_sim`` modules that ``path`` imports anywhere (also inside functions): for
    ``from package import name`` the module ``package.name`` when there is one, else ``package``."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.split(".")[0] == "rover_sim")
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "rover_sim":
            assert node.level == 0, f"{path}: relative import"
            for alias in node.names:
                name = f"{node.module}.{alias.name}"
                found.add(name if name in SIM_MODULES else node.module)
    return found


def sim_layer(module: str) -> str | None:
    """``world``, ``studies`` or ``apps`` for a module inside one of them; None for ``rover_sim`` itself."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_rover_sim_module_is_in_a_layer() -> None:
    subpackages = {p.parent.name for p in SIM.glob("*/__init__.py")}
    assert subpackages == set(SIM_LAYERS)
    loose = sorted(p.name for p in SIM.glob("*.py") if p.name != "__init__.py")
    assert not loose, f"rover_sim/{loose}: put them in one of {SIM_LAYERS}"
    for name in subpackages:
        doc = ast.get_docstring(ast.parse((SIM / name / "__init__.py").read_text()))
        assert doc and "\n" not in doc.strip(), f"rover_sim/{name}/__init__.py needs a one-line docstring"


@pytest.mark.parametrize("layer", SIM_LAYERS)
def test_rover_sim_imports_point_down(layer: str) -> None:
    """apps -> studies -> world -> rover_slip_loc: no module imports a layer above its own."""
    allowed = set(SIM_LAYERS[: SIM_LAYERS.index(layer) + 1])
    wrong = [f"{path.relative_to(REPO)} imports {module}"
             for path in sorted((SIM / layer).rglob("*.py"))
             for module in sorted(sim_imports(path))
             if sim_layer(module) not in allowed]
    assert not wrong, "\n".join(wrong)


def test_no_import_cycle_among_rover_sim_modules() -> None:
    """Counting the imports inside functions too: a circle there is a circle all the same."""
    graph = {module: sorted(sim_imports(path) - {module}) for module, path in SIM_MODULES.items()}
    unknown = sorted(f"{m} imports {t}" for m, targets in graph.items() for t in targets if t not in graph)
    assert not unknown, "\n".join(unknown)
    state: dict[str, int] = {}  # 1: on the current path, 2: done (no circle through it)
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = 1
        path.append(module)
        for target in graph[module]:
            if state.get(target) == 1:
                return path[path.index(target):] + [target]
            if target not in state and (circle := visit(target)):
                return circle
        path.pop()
        state[module] = 2
        return None

    for module in graph:
        if module not in state and (circle := visit(module)):
            pytest.fail("import circle: " + " -> ".join(circle))

"""`colcon build` lays the package out as `ros2 run` and `ros2 launch` expect.

The package is built from the working tree into a temporary build/install base with the colcon
of the virtual environment (colcon-core + colcon-ros from PyPI). ``--paths`` names the package
directory itself: the PyPI colcon has no ``--packages-select`` (colcon-package-selection is
not installed), and a recursive crawl of the repository would walk into ``.venv``.
"""
from __future__ import annotations

import configparser
import os
import shutil
import signal
import subprocess
import threading
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "rover_slip_loc"
BUILD_TIMEOUT_S = 120
RUN_TIMEOUT_S = 30


def colcon_executable() -> str:
    """The colcon next to this Python (the venv's), else the one on PATH."""
    beside = Path(sys.executable).parent / "colcon"
    found = str(beside) if beside.is_file() else shutil.which("colcon")
    if found is None:
        pytest.fail("colcon is not installed (requirements.txt pins colcon-core and colcon-ros)")
    return found


@pytest.fixture(scope="module")
def prefix(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The install prefix of the package, built once for this module."""
    base = tmp_path_factory.mktemp("colcon")
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, PYTHONDONTWRITEBYTECODE="1")
    result = subprocess.run(
        [colcon_executable(), "--log-base", str(base / "log"), "build",
         "--paths", str(REPO),
         "--build-base", str(base / "build"), "--install-base", str(base / "install")],
        cwd=base, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S,
    )
    assert result.returncode == 0, f"colcon build failed:\n{result.stdout}\n{result.stderr}"
    assert f"Finished <<< {PACKAGE}" in result.stdout, result.stdout
    return base / "install" / PACKAGE


def site_packages(prefix: Path) -> Path:
    """The install's Python path (``lib/pythonX.Y/site-packages``)."""
    (path,) = prefix.glob("lib/python*/site-packages")
    return path


def console_scripts(prefix: Path) -> dict[str, str]:
    """name -> ``module:function`` of the console_scripts, from the installed egg-info."""
    (entry_points,) = site_packages(prefix).glob(f"{PACKAGE}-*.egg-info/entry_points.txt")
    parser = configparser.ConfigParser()
    parser.read(entry_points)
    return dict(parser["console_scripts"])


def install_env(prefix: Path) -> dict[str, str]:
    """The environment a sourced install gives: its Python path and ament prefix first."""
    return dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(site_packages(prefix)), os.environ.get("PYTHONPATH", "")]),
        AMENT_PREFIX_PATH=os.pathsep.join([str(prefix), sys.prefix]),
        PYTHONDONTWRITEBYTECODE="1",
    )


def run_python(prefix: Path, code: str) -> subprocess.CompletedProcess[str]:
    """Run Python code against the install (cwd outside the repository, so that the source
    tree is not importable through the current directory)."""
    return subprocess.run(
        [sys.executable, "-c", code], cwd=prefix, env=install_env(prefix),
        capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
    )


def test_every_console_script_is_an_executable_in_lib(prefix: Path) -> None:
    """`ros2 run rover_slip_loc <name>` looks in lib/rover_slip_loc/ (setup.cfg)."""
    scripts = console_scripts(prefix)
    assert {"bag_recorder", "bag_player"} <= set(scripts)
    for name in scripts:
        executable = prefix / "lib" / PACKAGE / name
        assert executable.is_file(), f"{name} is not installed in {executable.parent}"
        assert os.access(executable, os.X_OK), f"{executable} is not executable"
        assert executable.read_text().startswith("#!"), f"{executable} has no shebang"


def test_ament_index_and_share_files(prefix: Path) -> None:
    """Marker, package.xml, config (with scenarios and worlds) and launch files under share/."""
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    assert marker.is_file()
    share = prefix / "share" / PACKAGE
    assert (share / "package.xml").read_text() == (REPO / "package.xml").read_text()
    for pattern in ("config/*.yaml", "config/scenarios/*.yaml", "config/worlds/*.yaml", "launch/*.launch.py"):
        in_repo = {path.name for path in REPO.glob(pattern)}
        installed = {path.name for path in share.glob(pattern)}
        assert in_repo <= installed, f"{pattern}: {sorted(in_repo - installed)} not installed"
    assert {path.name for path in share.glob("config/*.yaml")}, "no config/*.yaml installed"
    assert (share / "launch").is_dir()


def test_every_module_is_installed(prefix: Path) -> None:
    """Every module of the packages (directories with __init__.py) is in the install."""
    installed = site_packages(prefix)
    missing = []
    for top in ("rover_slip_loc", "rover_sim"):
        for module in sorted((REPO / top).rglob("*.py")):
            package_dirs = [module.parent, *module.parent.parents]
            inside = package_dirs[: package_dirs.index(REPO)]
            if all((directory / "__init__.py").is_file() for directory in inside):
                relative = module.relative_to(REPO)
                if not (installed / relative).is_file():
                    missing.append(str(relative))
    assert not missing, f"not installed: {missing}"
    assert (installed / PACKAGE / "bags" / "writer.py").is_file()


def test_installed_package_runs_from_the_install(prefix: Path) -> None:
    """With the install's PYTHONPATH the installed copy is imported, finds its config through
    the ament index, and the first importable executable answers --help."""
    result = run_python(prefix, "import rover_slip_loc; print(rover_slip_loc.__file__)")
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()).is_relative_to(prefix), result.stdout

    result = run_python(
        prefix, "from rover_slip_loc.resources import share_dir; print(share_dir())"
    )
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()) == prefix / "share" / PACKAGE

    scripts = console_scripts(prefix)
    importable = []
    for name, target in scripts.items():
        module = target.split(":")[0].strip()
        probe = run_python(prefix, f"import importlib.util; print(bool(importlib.util."
                                   f"find_spec('{module}')))")
        if probe.returncode == 0 and probe.stdout.strip() == "True":
            importable.append(name)
    assert {"bag_recorder", "bag_player"} <= set(importable)
    first = next(name for name in scripts if name in importable)
    result = subprocess.run(
        [str(prefix / "lib" / PACKAGE / first), "--help"], cwd=prefix, env=install_env(prefix),
        capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
    )
    assert result.returncode == 0, result.stderr
    assert "usage" in result.stdout.lower(), result.stdout


def test_installed_slip_estimator_starts_with_its_params_file(prefix: Path) -> None:
    """``ros2 run rover_slip_loc slip_estimator --ros-args --params-file config/slip_estimator.yaml``
    on the install: the node starts with the file's parameters and stops cleanly on SIGINT."""
    params = prefix / "share" / PACKAGE / "config" / "slip_estimator.yaml"
    process = subprocess.Popen(
        [str(prefix / "lib" / PACKAGE / "slip_estimator"), "--ros-args", "--params-file", str(params)],
        cwd=prefix, env=install_env(prefix), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    output = []
    watchdog = threading.Timer(RUN_TIMEOUT_S, process.kill)  # bounds the read loop below
    watchdog.start()
    try:
        assert process.stdout is not None
        for line in process.stdout:
            output.append(line)
            if "assumed soil drift" in line:
                break
        process.send_signal(signal.SIGINT)
        process.wait(timeout=RUN_TIMEOUT_S)
    finally:
        watchdog.cancel()
        if process.poll() is None:
            process.kill()
    assert any("assumed soil drift" in line for line in output), "".join(output)
    assert process.returncode == 0, "".join(output)


def test_colcon_test_runs_the_pytest_suite(prefix: Path) -> None:
    """``colcon test`` on the build runs this package's pytest suite (a subset here, by -k,
    to keep the time down) and reports it in ``build/rover_slip_loc/pytest.xml``."""
    base = prefix.parents[1]
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, PYTHONDONTWRITEBYTECODE="1")
    result = subprocess.run(
        [colcon_executable(), "--log-base", str(base / "log"), "test", "--paths", str(REPO),
         "--build-base", str(base / "build"), "--install-base", str(base / "install"),
         "--pytest-args", "-q", "-k", "test_config"],
        cwd=base, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S,
    )
    assert result.returncode == 0, f"colcon test failed:\n{result.stdout}\n{result.stderr}"
    report = (base / "build" / PACKAGE / "pytest.xml").read_text()
    tests = int(report.split('tests="')[1].split('"')[0])
    assert tests > 10 and 'failures="0"' in report and 'errors="0"' in report, report[:400]

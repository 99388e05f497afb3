"""Where the installed data files (config, launch) are, from a source checkout or an install."""
from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

from rover_slip_loc.errors import ConfigError

PACKAGE = "rover_slip_loc"


def _ament_share_dir() -> Path | None:
    """The share directory registered in the ament index, if there is an index naming us."""
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE))
    except (ImportError, LookupError, OSError, ValueError):  # no index, or not in it
        return None


def _share_candidates() -> Iterator[Path]:
    """Package share directories, in the order they are tried."""
    yield Path(__file__).resolve().parents[1]  # a source checkout
    ament = _ament_share_dir()  # colcon install, or a sourced workspace
    if ament is not None:
        yield ament
    yield Path(sys.prefix) / "share" / PACKAGE  # a pip install into a venv


def share_dir() -> Path:
    """The directory holding ``config/`` (and ``launch/``) for this package."""
    tried = []
    for candidate in _share_candidates():
        if (candidate / "config" / "rover_exomars.yaml").is_file():
            return candidate
        tried.append(str(candidate))
    raise ConfigError(f"cannot find the {PACKAGE} config directory; tried: {', '.join(tried)}")


def config_path(*parts: str) -> Path:
    """Path of a file under ``config/``, e.g. ``config_path('soils.yaml')``."""
    return share_dir().joinpath("config", *parts)

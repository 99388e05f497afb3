"""A soil map: which soil of ``config/soils.yaml`` is where, and how sure the map is of it.

Files (docs/soil_maps.md), in the conventions of nav2's map_server:

* a **map YAML** with ``image`` (path, relative to the YAML's directory), ``resolution`` [m per
  pixel], ``origin`` ``[x, y, yaw]`` (the lower-left corner of the lower-left pixel [m]; yaw
  must be 0), ``mode: raw`` (required: the pixel value *is* the class id, as map_server's raw
  mode passes 0..100 through); ``negate``, ``occupied_thresh``, ``free_thresh`` are accepted
  and ignored (map_server reads them in every mode but uses them only outside raw mode;
  :func:`save_soil_map` writes them so that map_server loads our files). Optional ``classes``:
  the class table's path;
* an **8-bit grayscale image** (binary PGM or PNG, :mod:`rover_slip_loc.maps.images`) whose
  pixel value is a class id; image row 0 is the **north** edge (map_server's convention);
* a **class table** YAML: ``classes: {id: {soil: NAME, confidence: C}}`` with NAME a soil of
  ``config/soils.yaml`` and C in (0, 1], and ``unknown_id`` (default 255): the id of cells of
  unknown soil.

In memory (:class:`SoilMap`) row 0 is the **south** edge (as ``nav_msgs/OccupancyGrid`` and
the simulator's worlds): cell ``(i, j)`` covers ``x`` in ``[x0 + j r, x0 + (j + 1) r)`` and
``y`` in ``[y0 + i r, y0 + (i + 1) r)``. Coordinates are the estimator's (east, north) [m].
"""
from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rover_slip_loc.errors import ConfigError, MapError
from rover_slip_loc.maps.images import read_gray8, write_pgm, write_png
from rover_slip_loc.physics.config import load_soils

DEFAULT_UNKNOWN_ID = 255
ALLOWED_MODES = ("raw",)
IGNORED_KEYS = ("negate", "occupied_thresh", "free_thresh")
"""map_server keys accepted and ignored in raw mode."""
_EDGE_TOLERANCE = 1e-9
"""A coordinate within this many cells of a cell edge is on the edge (so 0.3 m with 0.1 m
cells is in cell 3, as written, not in cell 2 by rounding)."""


@dataclass(frozen=True)
class SoilClass:
    """One row of the class table: ``soil`` a name of ``config/soils.yaml``; ``confidence``
    in (0, 1] the probability that a cell of this class has that soil."""

    soil: str
    confidence: float

    def __post_init__(self) -> None:
        if not isinstance(self.soil, str) or not self.soil:
            raise MapError(f"soil class: soil {self.soil!r}: allowed is a soil name of config/soils.yaml")
        c = self.confidence
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not (0.0 < c <= 1.0):
            raise MapError(f"soil class {self.soil}: confidence {c!r}: allowed is a number in (0, 1]")
        object.__setattr__(self, "confidence", float(c))


@dataclass(frozen=True)
class ClassTable:
    """A class table: class id (0..255) -> :class:`SoilClass`, and the id of unknown cells."""

    classes: Mapping[int, SoilClass]
    unknown_id: int = DEFAULT_UNKNOWN_ID
    source: str = "class table"

    def __post_init__(self) -> None:
        _check_classes(self.classes, self.unknown_id, self.source)
        object.__setattr__(self, "classes", dict(sorted((int(k), v) for k, v in self.classes.items())))


def _check_classes(classes: Mapping[int, SoilClass], unknown_id: int, where: str) -> None:
    if not classes:
        raise MapError(f"{where}: no classes; allowed: at least one class id -> {{soil, confidence}}")
    if isinstance(unknown_id, bool) or not isinstance(unknown_id, (int, np.integer)) or not 0 <= unknown_id <= 255:
        raise MapError(f"{where}: unknown_id {unknown_id!r}: allowed is an integer in 0..255")
    for key, cls in classes.items():
        if isinstance(key, bool) or not isinstance(key, (int, np.integer)) or not 0 <= key <= 255:
            raise MapError(f"{where}: class id {key!r}: allowed is an integer in 0..255 (a pixel value)")
        if not isinstance(cls, SoilClass):
            raise MapError(f"{where}: class {key}: {cls!r} is not a SoilClass")
    if unknown_id in classes:
        raise MapError(f"{where}: class id {unknown_id} is also unknown_id; allowed: unknown_id not in the classes")


@dataclass(frozen=True, eq=False)
class SoilMap:
    """A soil-class grid with its class table (module docstring: files and conventions).

    ``class_ids``: ``(ny, nx)`` uint8, **row 0 at the south** (the origin's row);
    ``resolution`` [m] the side of a cell; ``origin`` ``(x, y)`` [m] the lower-left corner of
    cell (0, 0); ``classes``: class id -> :class:`SoilClass`; ``unknown_id``: the id of cells
    of unknown soil. Every id in ``class_ids`` must be in ``classes`` or be ``unknown_id``
    (MapError otherwise: a class without a soil). ``source`` names where the map came from
    (for messages)."""

    class_ids: np.ndarray
    resolution: float
    origin: tuple[float, float]
    classes: Mapping[int, SoilClass]
    unknown_id: int = DEFAULT_UNKNOWN_ID
    source: str = "soil map"
    _lookup: dict[int, dict[str, float]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        where = self.source
        ids = np.asarray(self.class_ids)
        if ids.ndim != 2 or 0 in ids.shape:
            raise MapError(f"{where}: class_ids of shape {ids.shape}; allowed: a non-empty (ny, nx) grid")
        if ids.dtype != np.uint8:
            if not np.issubdtype(ids.dtype, np.integer) or ids.min() < 0 or ids.max() > 255:
                raise MapError(f"{where}: class_ids of dtype {ids.dtype}; allowed: integers in 0..255 (uint8)")
            ids = ids.astype(np.uint8)
        ids = ids.copy()
        ids.flags.writeable = False
        r = self.resolution
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not (math.isfinite(r) and r > 0.0):
            raise MapError(f"{where}: resolution {r!r}: allowed is a finite number > 0 [m]")
        origin = tuple(self.origin)
        if len(origin) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in origin):
            raise MapError(f"{where}: origin {self.origin!r}: allowed is (x, y), finite [m]")
        _check_classes(self.classes, self.unknown_id, where)
        classes = dict(sorted((int(k), v) for k, v in self.classes.items()))
        present = set(np.unique(ids).tolist()) - {int(self.unknown_id)}
        missing = sorted(present - set(classes))
        if missing:
            raise MapError(
                f"{where}: class id {missing[0]} is in {int(np.count_nonzero(ids == missing[0]))} cells but has no soil "
                f"(ids without a soil: {', '.join(map(str, missing))}); allowed: the class table's ids "
                f"{', '.join(map(str, classes))} or unknown_id {self.unknown_id}")
        object.__setattr__(self, "class_ids", ids)
        object.__setattr__(self, "resolution", float(r))
        object.__setattr__(self, "origin", (float(origin[0]), float(origin[1])))
        object.__setattr__(self, "classes", classes)
        object.__setattr__(self, "unknown_id", int(self.unknown_id))
        object.__setattr__(self, "_lookup", {k: _probabilities(c, self.soils) for k, c in classes.items()})

    # -- geometry ---------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` cells."""
        return self.class_ids.shape  # type: ignore[return-value]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` [m] of the grid."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return x0, x0 + nx * self.resolution, y0, y0 + ny * self.resolution

    def cell_indices(self, xs: Any, ys: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, cols, inside)`` of points ``(xs, ys)`` [m] (arrays of one shape): the cell
        holding each point (half-open cells, module docstring) and whether it is in the grid
        (non-finite points are outside)."""
        xs, ys = np.broadcast_arrays(np.asarray(xs, dtype=float), np.asarray(ys, dtype=float))
        with np.errstate(invalid="ignore"):
            cols = _cell(xs, self.origin[0], self.resolution)
            rows = _cell(ys, self.origin[1], self.resolution)
            ny, nx = self.shape
            inside = np.isfinite(cols) & np.isfinite(rows) & (cols >= 0) & (cols < nx) & (rows >= 0) & (rows < ny)
        rows = np.where(inside, rows, 0).astype(np.intp)
        cols = np.where(inside, cols, 0).astype(np.intp)
        return rows, cols, inside

    def contains(self, x: float, y: float) -> bool:
        """Whether ``(x, y)`` [m] is inside the grid (known soil or not)."""
        return bool(self.cell_indices(x, y)[2])

    # -- lookups ----------------------------------------------------------------------------

    @property
    def soils(self) -> tuple[str, ...]:
        """The soils the class table names, each once, in order of their first class id."""
        return tuple(dict.fromkeys(c.soil for c in self.classes.values()))

    def class_at(self, x: float, y: float) -> int | None:
        """The class id at ``(x, y)`` [m]; None outside the grid or in an unknown cell."""
        rows, cols, inside = self.cell_indices(x, y)
        if not inside:
            return None
        cid = int(self.class_ids[rows, cols])
        return None if cid == self.unknown_id else cid

    def soil_probabilities(self, x: float, y: float) -> dict[str, float]:
        """Prior probability of each soil of :attr:`soils` at ``(x, y)`` [m].

        In a cell of class with soil ``s`` and confidence ``c``: ``c`` on ``s`` and ``1 - c``
        shared evenly by the other soils the table names; in an unknown cell or outside the
        grid: uniform over those soils. ``sum(result.values()) == 1.0`` exactly (the last
        rounding error is put on the largest entry). A new dict on every call."""
        cid = self.class_at(x, y)
        return dict(self._lookup[cid] if cid is not None else _uniform(self.soils))

    def covers(self, xs: Any, ys: Any) -> float:
        """The fraction of points ``(xs, ys)`` [m] that fall in cells of known soil (a route's
        samples: 1.0 = the map covers the route). Raises ValueError for no points."""
        rows, cols, inside = self.cell_indices(xs, ys)
        if inside.size == 0:
            raise ValueError("covers: no points given")
        known = inside & (self.class_ids[rows, cols] != self.unknown_id)
        return float(np.count_nonzero(known)) / float(inside.size)

    def table(self) -> ClassTable:
        """The class table of this map."""
        return ClassTable(self.classes, self.unknown_id, self.source)

    def with_ids(self, class_ids: np.ndarray, **changes: Any) -> SoilMap:
        """A map with other ``class_ids`` (and any other field changed), same class table."""
        fields = {"resolution": self.resolution, "origin": self.origin, "classes": self.classes,
                  "unknown_id": self.unknown_id, "source": self.source, **changes}
        return SoilMap(class_ids, **fields)


def _cell(values: np.ndarray, start: float, size: float) -> np.ndarray:
    q = (values - start) / size
    nearest = np.round(q)
    q = np.where(np.abs(q - nearest) <= _EDGE_TOLERANCE * np.maximum(1.0, np.abs(q)), nearest, q)
    return np.floor(q)


def _exact(p: dict[str, float]) -> dict[str, float]:
    """``p`` with ``sum(p.values()) == 1.0`` exactly, the rounding put on the largest entry."""
    biggest = max(p, key=p.get)
    for _ in range(8):
        rest = 1.0 - sum(p.values())
        if rest == 0.0:
            break
        p[biggest] += rest
    return p


def _uniform(soils: Sequence[str]) -> dict[str, float]:
    return _exact({s: 1.0 / len(soils) for s in soils})


def _probabilities(cls: SoilClass, soils: Sequence[str]) -> dict[str, float]:
    if len(soils) == 1:
        return {cls.soil: 1.0}
    other = (1.0 - cls.confidence) / (len(soils) - 1)
    return _exact({s: cls.confidence if s == cls.soil else other for s in soils})


def soil_prior(soil_map: SoilMap | None, x: float, y: float, fallback_soil: str) -> dict[str, float]:
    """The soil probabilities an estimator uses at ``(x, y)`` [m]: the map's
    (:meth:`SoilMap.soil_probabilities`) inside the map, ``{fallback_soil: 1.0}`` (the
    single assumed soil) without a map or outside it."""
    if soil_map is None or not soil_map.contains(x, y):
        return {fallback_soil: 1.0}
    return soil_map.soil_probabilities(x, y)


# -- files ----------------------------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def _known_soils(path: str | None) -> tuple[str, ...]:
    return tuple(load_soils(path))


def _read_yaml(path: Path, what: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise MapError(f"cannot read {what} {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MapError(f"{what} {path} is not valid YAML ({first})") from None
    if not isinstance(data, dict):
        raise MapError(f"{what} {path} must hold a YAML mapping, got {type(data).__name__}")
    return data


def check_soil_names(table: ClassTable, soils_path: str | Path | None = None) -> None:
    """Raise MapError if a class of ``table`` names a soil not in ``config/soils.yaml`` (or
    ``soils_path``)."""
    try:
        known = _known_soils(None if soils_path is None else str(soils_path))
    except ConfigError as exc:
        raise MapError(f"{table.source}: cannot check the soil names: {exc}") from None
    for cid, cls in table.classes.items():
        if cls.soil not in known:
            raise MapError(f"{table.source}: class {cid}: soil {cls.soil!r} is not in config/soils.yaml; "
                           f"allowed: {', '.join(known)}")


def load_class_table(path: str | Path, soils_path: str | Path | None = None) -> ClassTable:
    """The class table YAML at ``path`` (module docstring), soil names checked against
    ``config/soils.yaml`` (or ``soils_path``). Raises MapError."""
    path = Path(path)
    data = _read_yaml(path, "soil class table")
    where = f"soil class table {path}"
    rows = data.get("classes")
    if not isinstance(rows, Mapping) or not rows:
        raise MapError(f"{where}: missing key 'classes'; allowed: a mapping of class id -> {{soil: NAME, confidence: C}}")
    unknown_id = data.get("unknown_id", DEFAULT_UNKNOWN_ID)
    classes: dict[int, SoilClass] = {}
    for key, row in rows.items():
        if isinstance(key, bool) or not isinstance(key, int) or not 0 <= key <= 255:
            raise MapError(f"{where}: class id {key!r}: allowed is an integer in 0..255 (a pixel value)")
        if not isinstance(row, Mapping) or set(row) != {"soil", "confidence"}:
            raise MapError(f"{where}: class {key}: {row!r}; allowed: {{soil: NAME, confidence: C}} with C in (0, 1]")
        try:
            classes[key] = SoilClass(row["soil"], row["confidence"])
        except MapError as exc:
            raise MapError(f"{where}: class {key}: {str(exc).split(': ', 1)[1]}") from None
    table = ClassTable(classes, unknown_id, where)
    check_soil_names(table, soils_path)
    return table


def load_soil_map(
    path: str | Path, classes: str | Path | ClassTable | None = None, *, soils_path: str | Path | None = None
) -> SoilMap:
    """The soil map of the map YAML at ``path`` (module docstring), with the class table
    ``classes`` (a path or a :class:`ClassTable`; None: the one the YAML names under
    ``classes``). The image is flipped so that row 0 is the south. Raises MapError naming the
    file, what was wrong and what is allowed."""
    path = Path(path)
    data = _read_yaml(path, "soil map")
    where = f"soil map {path}"

    def key(name: str) -> Any:
        if name not in data:
            raise MapError(f"{where}: missing key '{name}' (map_server keys: image, resolution, origin, mode)")
        return data[name]

    image = key("image")
    if not isinstance(image, str) or not image:
        raise MapError(f"{where}: image {image!r}: allowed is the image file's path (relative to the YAML's directory)")
    resolution = key("resolution")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float)) or not (math.isfinite(resolution) and resolution > 0):
        raise MapError(f"{where}: resolution {resolution!r}: allowed is a finite number > 0 [m per pixel]")
    origin = key("origin")
    if (not isinstance(origin, list) or len(origin) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in origin)):
        raise MapError(f"{where}: origin {origin!r}: allowed is [x, y, yaw], three finite numbers [m, m, rad]")
    if origin[2] != 0:
        raise MapError(f"{where}: origin yaw {origin[2]!r} rad: allowed is 0 (rotated soil maps are not supported)")
    mode = data.get("mode")
    if mode not in ALLOWED_MODES:
        said = "missing (map_server's default is trinary)" if mode is None else repr(mode)
        raise MapError(f"{where}: mode {said}: allowed is {', '.join(ALLOWED_MODES)} (the pixel value is the class id)")
    if classes is None:
        named = data.get("classes")
        if not isinstance(named, str) or not named:
            raise MapError(f"{where}: no class table: give one, or name it in the YAML under 'classes' (a path)")
        classes = path.parent / named
    table = classes if isinstance(classes, ClassTable) else load_class_table(classes, soils_path)
    if isinstance(classes, ClassTable):
        check_soil_names(table, soils_path)
    pixels = read_gray8(path.parent / image)
    return SoilMap(np.flipud(pixels), float(resolution), (float(origin[0]), float(origin[1])), table.classes,
                   table.unknown_id, source=where)


def save_soil_map(path: str | Path, soil_map: SoilMap, *, image_format: str = "pgm") -> tuple[Path, Path, Path]:
    """Write ``soil_map`` as a map YAML at ``path``, its image (``<stem>.pgm`` or ``.png``, row 0
    north) and its class table (``<stem>_classes.yaml``, named in the YAML), all in
    ``path``'s directory. Returns the three paths (yaml, image, class table)."""
    if image_format not in ("pgm", "png"):
        raise ValueError(f"image_format {image_format!r}: allowed is pgm or png")
    path = Path(path)
    image = path.with_suffix(f".{image_format}")
    table = path.with_name(f"{path.stem}_classes.yaml")
    (write_pgm if image_format == "pgm" else write_png)(image, np.flipud(soil_map.class_ids))
    table.write_text(
        "# Soil class table: class id (pixel value) -> soil of config/soils.yaml, confidence in (0, 1].\n"
        + yaml.safe_dump({
            "unknown_id": soil_map.unknown_id,
            "classes": {k: {"soil": c.soil, "confidence": c.confidence} for k, c in soil_map.classes.items()},
        }, sort_keys=False, default_flow_style=None))
    x0, y0 = soil_map.origin
    path.write_text(
        "# Soil map (map_server style, mode raw: the pixel value is a soil class id; docs/soil_maps.md).\n"
        "# negate / occupied_thresh / free_thresh are ignored in raw mode; present so that map_server loads it.\n"
        + yaml.safe_dump({
            "image": image.name, "resolution": soil_map.resolution, "origin": [x0, y0, 0.0], "mode": "raw",
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.25, "classes": table.name,
        }, sort_keys=False, default_flow_style=None))
    return path, image, table

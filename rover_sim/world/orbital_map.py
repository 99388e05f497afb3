"""Orbital soil maps: a world's true soil grid as an orbiter would map it, with controlled
errors, all drawn from one recorded seed (issue 13, item 3; docs/soil_maps.md).

:func:`derive_orbital_map` applies, in this order,

1. **shifted boundaries**: the whole grid moved by a random offset of ``boundary_shift_m`` in a
   random direction (rounded to the truth's cells; the realised offset is returned), edges
   extended;
2. **coarse pixels**: majority vote of the truth's cells in blocks of ``pixel_m`` (a multiple of
   the truth's resolution; ties go to the lowest class id, unknown cells do not vote);
3. **misclassified blobs**: the superlevel set of a smoothed noise field (blobs of about
   ``blob_m``) is given a wrong soil, chosen per pixel by the largest of one smoothed field per
   soil (so a blob mostly takes one soil), the threshold chosen so that the *total*
   misclassified fraction -- shift, coarse pixels and blobs together -- hits
   ``misclassified_fraction`` within ``tolerance``.

The misclassified fraction is measured against the truth at the truth's resolution
(:func:`misclassified_fraction`); every class of the result gets the confidence
``1 - realised fraction`` unless a ``confidence`` is given. The ``orbital_map`` console script
writes the files (:func:`main`).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter

from rover_slip_loc.errors import MapError, RoverSlipLocError
from rover_slip_loc.maps.soil_map import SoilClass, SoilMap, check_soil_names, load_soil_map, save_soil_map

PROG = "orbital_map"
EXIT_USAGE = 2
MAX_FRACTION = 0.9


@dataclass(frozen=True)
class OrbitalErrors:
    """What is wrong with an orbital map: ``misclassified_fraction`` F in [0, 0.9] of the
    truth's known area (the total, all errors together); ``boundary_shift_m`` [m] the length of
    the random offset; ``pixel_m`` [m] the orbiter's pixel (None: the truth's resolution);
    ``blob_m`` [m] the smoothing length of the misclassified blobs; ``confidence`` in (0, 1] of
    every class (None: 1 - the realised fraction); ``tolerance`` on F; ``seed`` of every draw."""

    misclassified_fraction: float = 0.0
    boundary_shift_m: float = 0.0
    pixel_m: float | None = None
    blob_m: float = 20.0
    confidence: float | None = None
    tolerance: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        def bad(name: str, allowed: str) -> MapError:
            return MapError(f"orbital map: {name} = {getattr(self, name)!r}: allowed is {allowed}")

        def finite(v: Any) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        if not (finite(self.misclassified_fraction) and 0.0 <= self.misclassified_fraction <= MAX_FRACTION):
            raise bad("misclassified_fraction", f"a number in [0, {MAX_FRACTION}]")
        if not (finite(self.boundary_shift_m) and self.boundary_shift_m >= 0.0):
            raise bad("boundary_shift_m", "a finite number >= 0 [m]")
        if self.pixel_m is not None and not (finite(self.pixel_m) and self.pixel_m > 0.0):
            raise bad("pixel_m", "a number > 0 [m], a multiple of the truth's resolution, or None")
        if not (finite(self.blob_m) and self.blob_m > 0.0):
            raise bad("blob_m", "a finite number > 0 [m]")
        if self.confidence is not None and not (finite(self.confidence) and 0.0 < self.confidence <= 1.0):
            raise bad("confidence", "a number in (0, 1], or None (1 - the realised fraction)")
        if not (finite(self.tolerance) and 0.0 < self.tolerance <= 0.5):
            raise bad("tolerance", "a number in (0, 0.5]")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise bad("seed", "an integer >= 0")


@dataclass(frozen=True)
class OrbitalMap:
    """A derived map: ``soil_map`` (at ``pixel_m``), ``realised_fraction`` misclassified against
    the truth, ``base_fraction`` the part due to the shift and the coarse pixels alone,
    ``shift_m`` the realised (dx, dy) offset [m], and the ``errors`` asked for."""

    soil_map: SoilMap
    realised_fraction: float
    base_fraction: float
    shift_m: tuple[float, float]
    errors: OrbitalErrors

    def record(self) -> dict[str, Any]:
        """What to store beside the map files (JSON-ready): the request, seed and results."""
        ny, nx = self.soil_map.shape
        return {"errors": asdict(self.errors), "realised_misclassified_fraction": self.realised_fraction,
                "base_misclassified_fraction": self.base_fraction, "realised_shift_m": list(self.shift_m),
                "resolution_m": self.soil_map.resolution, "shape": [ny, nx],
                "confidence": {k: c.confidence for k, c in self.soil_map.classes.items()}}


def truth_soil_map(class_ids: np.ndarray, class_names: Sequence[str], resolution: float,
                   origin: tuple[float, float], source: str = "truth") -> SoilMap:
    """The true soil map of a world's grid: ``class_ids`` ``(ny, nx)`` row 0 south, id ``k``
    the soil ``class_names[k]`` (a name of config/soils.yaml), every class at confidence 1
    (as ``rover_sim.world.worlds.World``: ``soil_grid``, ``class_names``, ``resolution``, ``origin``).
    Raises MapError for a name not in config/soils.yaml or an id without a name."""
    if not 1 <= len(class_names) <= 255:
        raise MapError(f"{source}: {len(class_names)} class names; allowed: 1..255")
    classes = {k: SoilClass(str(name), 1.0) for k, name in enumerate(class_names)}
    truth = SoilMap(np.asarray(class_ids), float(resolution), (float(origin[0]), float(origin[1])), classes, source=source)
    check_soil_names(truth.table())
    return truth


def _soil_index(soil_map: SoilMap, soils: Sequence[str]) -> np.ndarray:
    """Per class id (0..255): the index of its soil in ``soils``, -1 for unknown / no class."""
    table = np.full(256, -1, dtype=np.intp)
    for cid, cls in soil_map.classes.items():
        table[cid] = soils.index(cls.soil) if cls.soil in soils else len(soils)  # a soil the truth lacks: wrong
    return table


def misclassified_fraction(orbital: SoilMap, truth: SoilMap) -> float:
    """The fraction of the truth's known cells where ``orbital`` names another soil (sampled
    at the truth's cell centres; cells the orbital map leaves unknown or does not cover are not
    counted as misclassified). 0 if the truth has no known cell."""
    soils = list(truth.soils)
    truth_soil = _soil_index(truth, soils)[truth.class_ids]
    ny, nx = truth.shape
    x0, y0 = truth.origin
    xs = x0 + (np.arange(nx) + 0.5) * truth.resolution
    ys = y0 + (np.arange(ny) + 0.5) * truth.resolution
    rows, cols, inside = orbital.cell_indices(*np.meshgrid(xs, ys))
    orbital_soil = np.where(inside, _soil_index(orbital, soils)[orbital.class_ids[rows, cols]], -1)
    known = truth_soil >= 0
    wrong = known & (orbital_soil >= 0) & (orbital_soil != truth_soil)
    return float(np.count_nonzero(wrong)) / max(1, int(np.count_nonzero(known)))


def _shift(ids: np.ndarray, di: int, dj: int) -> np.ndarray:
    """``ids`` moved by (di rows north, dj columns east), edges extended."""
    ny, nx = ids.shape
    rows = np.clip(np.arange(ny) - di, 0, ny - 1)
    cols = np.clip(np.arange(nx) - dj, 0, nx - 1)
    return ids[np.ix_(rows, cols)]


def _block_counts(soil: np.ndarray, n_soils: int, factor: int) -> np.ndarray:
    """``(n_soils, cy, cx)``: per coarse block, how many of its cells have each soil (-1: none)."""
    ny, nx = soil.shape
    cy, cx = -(-ny // factor), -(-nx // factor)
    padded = np.full((cy * factor, cx * factor), -1, dtype=np.intp)
    padded[:ny, :nx] = soil
    blocks = padded.reshape(cy, factor, cx, factor)
    return np.stack([np.count_nonzero(blocks == s, axis=(1, 3)) for s in range(n_soils)])


def majority_vote(class_ids: np.ndarray, factor: int, unknown_id: int) -> np.ndarray:
    """Coarse class ids: each ``factor`` x ``factor`` block (partial at the north and east
    edges) takes its most frequent known id, the lowest id on a tie; ``unknown_id`` where the
    block has no known cell."""
    present = [int(v) for v in np.unique(class_ids) if v != unknown_id]
    if not present:
        ny, nx = class_ids.shape
        return np.full((-(-ny // factor), -(-nx // factor)), unknown_id, dtype=np.uint8)
    index = np.full(256, -1, dtype=np.intp)
    index[present] = np.arange(len(present))
    counts = _block_counts(index[class_ids], len(present), factor)
    coarse = np.asarray(present, dtype=np.uint8)[np.argmax(counts, axis=0)]  # argmax: the first (lowest id) on ties
    return np.where(counts.sum(axis=0) > 0, coarse, np.uint8(unknown_id)).astype(np.uint8)


def derive_orbital_map(truth: SoilMap, errors: OrbitalErrors) -> OrbitalMap:
    """The orbital map of ``truth`` with ``errors`` (module docstring). Raises MapError when
    the fraction cannot be hit: the shift and pixels alone misclassify more than F (+
    tolerance), or the blobs cannot add enough (e.g. one soil only)."""
    rng = np.random.default_rng(errors.seed)
    res = truth.resolution
    pixel = res if errors.pixel_m is None else errors.pixel_m
    factor = int(round(pixel / res))
    if factor < 1 or abs(factor * res - pixel) > 1e-6 * pixel:
        raise MapError(f"orbital map: pixel_m {pixel!r}: allowed is a whole multiple (>= 1) of the truth's resolution {res!r} m")
    soils = list(truth.soils)
    soil_of = _soil_index(truth, soils)
    first_id = {s: min(k for k, c in truth.classes.items() if c.soil == s) for s in soils}

    # 1. boundaries shifted
    angle = rng.uniform(0.0, 2.0 * math.pi)
    di = int(round(errors.boundary_shift_m * math.sin(angle) / res))
    dj = int(round(errors.boundary_shift_m * math.cos(angle) / res))
    # 2. coarse pixels
    coarse = majority_vote(_shift(truth.class_ids, di, dj), factor, truth.unknown_id)
    # 3. blobs: per coarse pixel, how the misclassified count changes if it takes its wrong soil
    counts = _block_counts(soil_of[truth.class_ids], len(soils), factor)  # of the (unshifted) truth
    known_cells = int(counts.sum())
    current = soil_of[coarse]
    known_pixel = current >= 0
    current_c = np.where(known_pixel, current, 0)
    right_now = np.take_along_axis(counts, current_c[None], axis=0)[0]
    wrong_now = np.where(known_pixel, counts.sum(axis=0) - right_now, 0)
    base = int(wrong_now.sum())
    sigma = errors.blob_m / pixel
    noise = gaussian_filter(rng.standard_normal(coarse.shape), sigma, mode="reflect")
    fields = np.stack([gaussian_filter(rng.standard_normal(coarse.shape), sigma, mode="reflect") for _ in soils])
    fields[current_c[None] == np.arange(len(soils))[:, None, None]] = -np.inf  # never the soil it has
    wrong_soil = np.argmax(fields, axis=0)
    right_after = np.take_along_axis(counts, wrong_soil[None], axis=0)[0]
    delta = np.where(known_pixel, right_now - right_after, 0)
    target = errors.misclassified_fraction * known_cells
    tol = errors.tolerance * known_cells
    if len(soils) < 2:
        order = np.empty(0, dtype=np.intp)
    else:
        candidates = np.flatnonzero(known_pixel.ravel())
        order = candidates[np.argsort(-noise.ravel()[candidates], kind="stable")]
    totals = base + np.concatenate([[0], np.cumsum(delta.ravel()[order])])
    k = int(np.argmin(np.abs(totals - target)))
    if abs(totals[k] - target) > tol:
        why = (f"the {errors.boundary_shift_m:g} m shift and {pixel:g} m pixels alone misclassify {base / max(1, known_cells):.1%}"
               if totals[k] > target else f"misclassifying every pixel reaches only {totals.max() / max(1, known_cells):.1%}"
               + (" (one soil only)" if len(soils) < 2 else ""))
        raise MapError(f"orbital map: misclassified_fraction {errors.misclassified_fraction:g} cannot be reached: {why}; "
                       f"allowed: a fraction within {errors.tolerance:g} of what the shift, pixels and soils allow")
    ids = coarse.copy().ravel()
    flip = order[:k]
    ids[flip] = np.asarray([first_id[soils[s]] for s in range(len(soils))], dtype=np.uint8)[wrong_soil.ravel()[flip]]
    ids = ids.reshape(coarse.shape)
    draft = truth.with_ids(ids, resolution=pixel, source=f"orbital map of {truth.source}")
    realised = misclassified_fraction(draft, truth)
    confidence = errors.confidence if errors.confidence is not None else max(1.0 - realised, 1e-6)
    classes = {cid: SoilClass(c.soil, confidence) for cid, c in truth.classes.items()}
    result = draft.with_ids(ids, classes=classes)
    return OrbitalMap(result, realised, base / max(1, known_cells), (dj * res, di * res), errors)


# -- the console script ---------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Derive an orbital soil map from a true one, with controlled errors: boundaries shifted, "
                    "coarse pixels (majority vote), a fraction of the area misclassified in blobs. Writes OUT.yaml, "
                    "its image, its class table and OUT_orbital.json (request, seed, realised fraction).")
    p.add_argument("--truth", required=True, type=Path, help="the true soil map: a soil-map YAML (docs/soil_maps.md)")
    p.add_argument("--classes", type=Path, help="its class table (default: the one the YAML names)")
    p.add_argument("--out", required=True, type=Path, help="the orbital map's YAML to write (its directory must exist)")
    p.add_argument("--fraction", type=float, default=0.0, help=f"misclassified fraction of the area, all errors together, [0, {MAX_FRACTION}] (default 0)")
    p.add_argument("--shift-m", type=float, default=0.0, help="length of the random boundary offset [m] (default 0)")
    p.add_argument("--pixel-m", type=float, help="orbiter pixel [m], a multiple of the truth's resolution (default: the truth's)")
    p.add_argument("--blob-m", type=float, default=20.0, help="size (smoothing length) of the misclassified blobs [m] (default 20)")
    p.add_argument("--confidence", type=float, help="confidence of every class, (0, 1] (default: 1 - the realised fraction)")
    p.add_argument("--tolerance", type=float, default=0.01, help="allowed |realised - fraction| (default 0.01)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0; recorded)")
    p.add_argument("--format", choices=("pgm", "png"), default="pgm", help="image format (default pgm)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``orbital_map --truth MAP.yaml --out OUT.yaml [--fraction F] ...``; exit 2 with one line on bad input."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its message (or --help)
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    try:
        truth = load_soil_map(args.truth, args.classes)
        errors = OrbitalErrors(args.fraction, args.shift_m, args.pixel_m, args.blob_m, args.confidence, args.tolerance, args.seed)
        orbital = derive_orbital_map(truth, errors)
        if not args.out.parent.is_dir():
            raise MapError(f"--out {args.out}: the directory {args.out.parent} does not exist")
        written = save_soil_map(args.out, orbital.soil_map, image_format=args.format)
        record = {"command": [PROG, *(sys.argv[1:] if argv is None else argv)], "truth": str(args.truth), **orbital.record()}
        provenance = args.out.with_name(f"{args.out.stem}_orbital.json")
        provenance.write_text(json.dumps(record, indent=2) + "\n")
    except (RoverSlipLocError, OSError) as exc:
        print(f"{PROG}: error: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    c = next(iter(orbital.soil_map.classes.values())).confidence
    print(f"{args.out}: {orbital.realised_fraction:.1%} misclassified (asked {args.fraction:.1%}; shift and pixels alone "
          f"{orbital.base_fraction:.1%}), shift ({orbital.shift_m[0]:g}, {orbital.shift_m[1]:g}) m, "
          f"{orbital.soil_map.resolution:g} m pixels, confidence {c:.3f}, seed {args.seed}; wrote "
          + ", ".join(p.name for p in (*written, provenance)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Terrain worlds (rover_sim.world.worlds): loading and bad input, determinism from the seed, the
soil grid's layout and patches, the height field's slope and gradient, gravity on the tangent plane."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from rover_slip_loc.errors import ConfigError, OutsideGridError, UnknownNameError
from rover_slip_loc.physics.config import load_rover, load_soils
from rover_slip_loc.physics.rover_model import gravity_in_body
from rover_sim.world.worlds import list_worlds, load_world, world_dir

ROVER = load_rover()
WORLDS = list_worlds()


def test_at_least_three_worlds_with_the_api_others_use():
    assert {"patches_flat", "rolling", "slopes"} <= set(WORLDS)
    soils = load_soils()
    for name in WORLDS:
        w = load_world(name)
        assert w.name == name and isinstance(w.seed, int)
        assert w.soil_grid.dtype == np.uint8 and w.soil_grid.ndim == 2 and not w.soil_grid.flags.writeable
        assert set(w.class_names) <= set(soils) and int(w.soil_grid.max()) < len(w.class_names)
        assert w.assumed_soil == max(w.class_shares, key=w.class_shares.get)
        x_min, x_max, y_min, y_max = w.extent
        assert (x_min, y_min) == w.origin and w.shape == (round((y_max - y_min) / w.resolution), round((x_max - x_min) / w.resolution))
        assert 300.0 <= w.route_length <= 450.0


def test_row_zero_is_the_south_edge():
    w = load_world("slopes")
    x0, y0 = w.origin
    r = w.resolution
    ny, nx = w.shape
    for row, col in [(0, 0), (0, nx - 1), (ny - 1, 0), (ny - 1, nx - 1), (17, 33)]:
        x, y = x0 + (col + 0.5) * r, y0 + (row + 0.5) * r  # the cell's centre: row counts north from origin_y
        assert w.soil_at(x, y) == w.class_names[w.soil_grid[row, col]]
        assert w.soil_probabilities(x, y) == {w.soil_at(x, y): 1.0}
    # The grid is not symmetric north-south, so a flipped lookup would be caught above.
    assert not np.array_equal(w.soil_grid, w.soil_grid[::-1])
    with pytest.raises(OutsideGridError, match="outside its grid"):
        w.soil_at(x0 - 0.01, y0 + 1.0)
    with pytest.raises(OutsideGridError):
        w.soil_id_at(np.array([x0 + 1.0, x0 + 1.0]), np.array([y0 + 1.0, y0 + ny * r]))


def test_class_areas_and_patches_of_tens_of_metres():
    for name in WORLDS:
        w = load_world(name)
        shares = w.class_shares
        for c, f in zip(w.class_names, w.area_fractions):
            assert shares[c] == pytest.approx(f, abs=2.0 / w.soil_grid.size)  # quantile cuts: exact to a cell
        g = w.soil_grid
        same = np.mean(np.concatenate([(g[1:] == g[:-1]).ravel(), (g[:, 1:] == g[:, :-1]).ravel()]))
        assert same > 0.85  # patches, not salt and pepper
        areas = np.concatenate([np.bincount(ndimage.label(g == c)[0].ravel())[1:] for c in range(len(w.class_names))]) * w.resolution**2
        side = math.sqrt(np.sum(areas**2) / np.sum(areas))  # area-weighted patch size
        assert 20.0 <= side <= 300.0 and len(areas) >= 10, (name, side, len(areas))


def test_same_seed_same_world_and_each_part_has_its_own_stream(tmp_path):
    a, b = load_world("rolling"), load_world("rolling")
    assert np.array_equal(a.soil_grid, b.soil_grid) and np.array_equal(a.hazards.centres, b.hazards.centres)
    xs, ys = np.meshgrid(np.linspace(-50, 150, 7), np.linspace(0, 380, 9))
    assert np.array_equal(a.height(xs, ys), b.height(xs, ys))
    text = (world_dir() / "rolling.yaml").read_text()
    other = tmp_path / "rolling_other.yaml"
    other.write_text(text.replace("seed: 1302", "seed: 1399"))
    c = load_world(other)
    assert not np.array_equal(a.soil_grid, c.soil_grid) and not np.allclose(a.height(xs, ys), c.height(xs, ys))
    fewer = tmp_path / "rolling_fewer_hazards.yaml"
    fewer.write_text(text.replace("count: 40 ", "count: 5 "))
    d = load_world(fewer)
    assert len(d.hazards.radii) < len(a.hazards.radii)
    assert np.array_equal(a.soil_grid, d.soil_grid) and np.array_equal(a.height(xs, ys), d.height(xs, ys))


@pytest.mark.parametrize("name", WORLDS)
def test_steepest_slope_is_the_configured_one(name):
    """Measured on a grid 8x finer than the cell (independent of the loader's search): never
    above the configured maximum, and reaching it."""
    w = load_world(name)
    x_min, x_max, y_min, y_max = w.extent
    step = w.resolution / 8.0
    xs, ys = np.meshgrid(np.arange(x_min, x_max + step / 2, step), np.arange(y_min, y_max + step / 2, step))
    steepest = math.degrees(float(w.slope(xs, ys).max()))
    configured = math.degrees(w.max_slope)
    assert steepest <= configured + 1e-6
    assert steepest >= configured - 0.02


def test_gradient_is_the_derivative_of_the_height():
    w = load_world("slopes")
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 400, 50), rng.uniform(-20, 80, 50)
    h = 1e-3
    gx, gy = w.gradient(x, y)
    np.testing.assert_allclose(gx, (w.height(x + h, y) - w.height(x - h, y)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(gy, (w.height(x, y + h) - w.height(x, y - h)) / (2 * h), atol=1e-8)
    for k in range(5):  # the scalar fast path agrees with the vectorised one
        assert w.height_field.slope_gradient(x[k], y[k]) == pytest.approx((gx[k], gy[k]), abs=1e-15)


def test_gravity_on_the_world_tangent_plane():
    g = ROVER.gravity
    flat = load_world("patches_flat")
    np.testing.assert_array_equal(flat.gravity_body(50.0, 20.0, 0.7, g), [-0.0, -0.0, -g])  # level
    w = load_world("slopes")
    rng = np.random.default_rng(1)
    for x, y, psi in zip(rng.uniform(0, 400, 20), rng.uniform(-20, 80, 20), rng.uniform(-math.pi, math.pi, 20)):
        gx, gy = w.gradient(x, y)
        slope, uphill = math.atan(math.hypot(gx, gy)), math.atan2(gy, gx)
        body = w.gravity_body(x, y, psi, g)
        assert np.linalg.norm(body) == pytest.approx(g, rel=1e-14)
        assert -body[2] == pytest.approx(g * math.cos(slope), rel=1e-14)
        np.testing.assert_allclose(body, gravity_in_body(slope, psi, g, uphill_azimuth=uphill), atol=1e-15)
        if slope > math.radians(1.0):
            up = w.gravity_body(x, y, uphill, g)
            assert up[0] == pytest.approx(-g * math.sin(slope), rel=1e-12) and abs(up[1]) < 1e-12  # climbing: pulled back
            across = w.gravity_body(x, y, uphill - 0.5 * math.pi, g)
            assert across[1] == pytest.approx(-g * math.sin(slope), rel=1e-12)  # uphill on the left: pulled right


def _write(tmp_path: Path, old: str, new: str, name: str = "slopes") -> Path:
    text = (world_dir() / f"{name}.yaml").read_text()
    assert old in text, old
    path = tmp_path / f"bad_{name}.yaml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, error, message", [
    ("kind: world", "kind: world\nsoil_map: x", ConfigError, "unknown key 'soil_map'; allowed keys: kind, description, seed"),
    ("  patch_scale_m: 10.0", "  patch_scale_m: 10.0\n  patch_m: 3", ConfigError, r"slopes.soil: unknown key 'patch_m'; allowed keys: classes, area_fractions, patch_scale_m"),
    ("  max_steer_deg: 20.0", "  max_steer_deg: 20.0\n  speed_gain: 1", ConfigError, "slopes.guidance: unknown key 'speed_gain'"),
    ("classes: [drift, mixed, cloddy]", "classes: [drift, sand, cloddy]", UnknownNameError, "unknown soil 'sand'; known soils: cloddy, drift, hard, mixed"),
    ("cell_size_m: 2.0", "cell_size_m: -2.0", ConfigError, r"slopes.cell_size_m = -2.0: allowed range is \[0.25, 20.0\]"),
    ("max_slope_deg: 15.0", "max_slope_deg: 40.0", ConfigError, r"slopes.terrain.max_slope_deg = 40.0: allowed range is \[0.0, 25.0\]"),
    ("area_fractions: [0.40, 0.35, 0.25]", "area_fractions: [0.40, 0.35, 0.35]", ConfigError, "summing to 1"),
    ("area_fractions: [0.40, 0.35, 0.25]", "area_fractions: [0.40, 0.60]", ConfigError, "must be a list of 3 numbers"),
    ("[400.0, 60.0]]", "[500.0, 60.0]]", ConfigError, r"waypoints_m\[2\] = \(500, 60\) m: must lie inside area_m"),
    ("seed: 1303", "seed: 1.5", ConfigError, "slopes.seed = 1.5: must be an integer"),
    ("modes: 2 ", "modes: 0 ", ConfigError, r"slopes.terrain.modes = 0: must be an integer in \[1, 64\]"),
    ("kind: world", "kind: traverse", ConfigError, "expected 'world'"),
    ("target_speed_mh: 40.0", "target_speed_mh: 2.0", ConfigError, "v_min_mh = 3.6: must not exceed target_speed_mh"),
])
def test_bad_world_files_name_the_key_and_what_is_allowed(tmp_path, old, new, error, message):
    with pytest.raises(error, match=message):
        load_world(_write(tmp_path, old, new))


def test_unknown_world_lists_the_known_ones():
    with pytest.raises(UnknownNameError, match="unknown world 'moon'; known worlds: .*patches_flat.*slopes"):
        load_world("moon")

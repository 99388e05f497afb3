#!/usr/bin/env python3
"""Mutation check: does the test suite notice a deliberate bug in the physics or the estimator?

Each entry of ``MUTATIONS`` below is one source edit: an exact snippet of a file, which must
occur in it exactly once, and its replacement; and the tests that are *about* that code (fast,
targeted ones). For every mutation the script

1. writes the mutated file into a scratch copy of the working tree (a temporary directory;
   the working tree itself is never touched),
2. runs the tests named for it there (and, with ``--full``, the whole suite),
3. puts the original file back,

and reports which of the named tests fail ("catch" the mutation). Before any mutation the named
tests run once on the unmutated copy and must all pass (otherwise a "catch" would mean nothing).

Exit status 0 when every mutation is caught by at least one of its named tests; 1 when one
survives, a snippet no longer applies (occurs 0 or 2+ times: the table needs updating), or a
named test fails on the unmutated code; 2 on bad arguments.

    .venv/bin/python tools/mutation_check.py                 # every mutation, its named tests
    .venv/bin/python tools/mutation_check.py --full          # ... and the whole suite for each (slow)
    .venv/bin/python tools/mutation_check.py --only kernel-fy-sign eq10-fy-sign
    .venv/bin/python tools/mutation_check.py --list

Adding a mutation: append a ``Mutation(...)`` to ``MUTATIONS`` (keep ``name`` unique); ``find``
is copied verbatim from the source (indentation included), ``tests`` are pytest node ids
relative to the repository root. The table in docs/testing.md is this script's ``--markdown``
output.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Not copied into the scratch tree: version control, the environment, caches and outputs.
IGNORED = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.pyc", "*.egg-info", ".pytest_cache",
                                 "build", "install", "log", "out")
PER_MUTATION_TIMEOUT_S = 900


@dataclass(frozen=True)
class Mutation:
    """One deliberate bug: replace ``find`` (exactly once in ``path``) by ``replace``."""

    name: str  # short unique id
    what: str  # the bug, in words
    path: str  # file, relative to the repository root
    find: str  # exact snippet, must occur exactly once
    replace: str
    tests: tuple[str, ...]  # pytest node ids about this code; at least one must fail


KERNEL = "rover_slip_loc/physics/terramechanics_kernel.py"
ROVER_MODEL = "rover_slip_loc/physics/rover_model.py"
DYNAMICS = "rover_slip_loc/physics/dynamics.py"
ESTIMATORS = "rover_slip_loc/estimation/estimators.py"
T_TERRA = "test/physics/test_terramechanics.py"
T_ROVER = "test/physics/test_rover_model.py"
T_DYN = "test/physics/test_dynamics.py"
T_EST = "test/estimation/test_estimators.py"
TERRAMECHANICS = "rover_slip_loc/physics/terramechanics.py"
T_TORQUE = "test/physics/test_terramechanics_torque.py"
METRICS = "rover_slip_loc/evaluation/metrics.py"
LAUNCH = "launch/demo.launch.py"

MUTATIONS: list[Mutation] = [
    # --- contact model (Eqs. 1–9) ------------------------------------------------------------
    Mutation(
        "kernel-fy-sign", "Fy of Eq. 6 with the wrong sign in the compiled kernel", KERNEL,
        "return load, slope, fx, -fy_integral, -(r * r) * b * mz_integral",
        "return load, slope, fx, fy_integral, -(r * r) * b * mz_integral",
        (f"{T_TERRA}::test_lateral_force_and_aligning_moment_are_odd_in_sideslip",
         f"{T_TERRA}::test_fast_quadrature_agrees_with_adaptive_reference"),
    ),
    Mutation(
        "bulldozing-off", "the bulldozing term of Eq. 6 dropped", KERNEL,
        "bulldoze_sign = math.tanh(sideslip / p[P_BULLDOZING_SIDESLIP])",
        "bulldoze_sign = 0.0 * math.tanh(sideslip / p[P_BULLDOZING_SIDESLIP])",
        (f"{T_TERRA}::test_bulldozing_is_continuous_through_zero_sideslip",
         f"{T_TERRA}::test_fast_quadrature_agrees_with_adaptive_reference"),
    ),
    Mutation(
        "eq1-k-width", "Eq. 1's k with kc times the width instead of over it", TERRAMECHANICS,
        "self.k = soil.kc / self.width + soil.kphi",
        "self.k = soil.kc * self.width + soil.kphi",
        (f"{T_TERRA}::test_pressure_constant_and_flat_depth_of_table_2",),
    ),
    Mutation(
        "eq7-d2-cot-phi", "Eq. 7's D2 multiplied by cot(phi) instead of divided", TERRAMECHANICS,
        "self.d2 = cot_xc + cot_xc**2 * self.tan_phi",
        "self.d2 = cot_xc + cot_xc**2 / self.tan_phi",
        (f"{T_TERRA}::test_bulldozing_coefficients_are_rankines_passive_ones",),
    ),
    # --- rover model (Eqs. 5, 10, 11) --------------------------------------------------------
    Mutation(
        "wheel-centre-velocity", "wheel-centre velocity with the yaw term r x of the wrong sign", ROVER_MODEL,
        "vy = v[:, None] + r[:, None] * first.wheel_x",
        "vy = v[:, None] - r[:, None] * first.wheel_x",
        (f"{T_ROVER}::test_wheel_velocities_are_the_time_derivative_of_the_wheel_positions",),
    ),
    Mutation(
        "eq5-braking-branch", "Eq. 5: only the driving branch (slip always relative to the rim speed)", ROVER_MODEL,
        "scale = np.maximum(np.abs(rim_speed), np.abs(wheel_speed))",
        "scale = np.abs(rim_speed)",
        (f"{T_ROVER}::test_slip_braking_branch_is_relative_to_the_ground_speed",),
    ),
    Mutation(
        "slip-regularisation", "Eq. 5 without its standstill regularisation", ROVER_MODEL,
        "np.clip((rim_speed - wheel_speed) / np.hypot(scale, SPEED_EPS), -1.0, 1.0)",
        "np.clip((rim_speed - wheel_speed) / scale, -1.0, 1.0)",
        (f"{T_ROVER}::test_slip_is_finite_and_bounded_at_and_near_standstill",),
    ),
    Mutation(
        "eq10-fy-sign", "Eqs. 10–11 with the lateral wheel forces of the wrong sign", ROVER_MODEL,
        "fx, fy, mz = wheels.contact.fx, wheels.contact.fy, wheels.contact.mz",
        "fx, fy, mz = wheels.contact.fx, -wheels.contact.fy, wheels.contact.mz",
        (f"{T_ROVER}::test_lateral_forces_resist_a_sideways_slide_and_a_spin",),
    ),
    Mutation(
        "heun-to-euler", "quasi-static pose integration by Euler instead of Heun's rule", DYNAMICS,
        "        x += 0.5 * h * (vx0 + vx1)\n        y += 0.5 * h * (vy0 + vy1)\n        psi = psi + 0.5 * h * (state.r + end.r)\n",
        "        x += h * vx0\n        y += h * vy0\n        psi = psi_end\n",
        (f"{T_DYN}::test_stiff_and_quasi_static_integration_agree_after_the_transient",),
    ),
    # --- terrain worlds (issue 13) --------------------------------------------------------------
    Mutation(
        "terrain-gravity-roll-sign", "gravity on a tilted plane with the uphill azimuth measured the wrong way (roll flipped)", ROVER_MODEL,
        "off = uphill_azimuth - psi",
        "off = psi - uphill_azimuth",
        (f"{T_ROVER}::test_gravity_on_a_plane_rising_towards_any_azimuth",),
    ),
    Mutation(
        "world-row-zero-north", "the world's soil lookup with row 0 at the north edge", "rover_sim/world/worlds.py",
        "row = np.floor((np.asarray(y, dtype=float) - self.origin[1]) / self.resolution).astype(int)",
        "row = self.soil_grid.shape[0] - 1 - np.floor((np.asarray(y, dtype=float) - self.origin[1]) / self.resolution).astype(int)",
        ("test/sim/world/test_worlds.py::test_row_zero_is_the_south_edge",),
    ),
    Mutation(
        "terrain-roll-is-pitch", "the accelerometer's roll error drawn equal to its pitch error", "rover_sim/world/sensors.py",
        "float(roll_err[k]), float(pitch_err[k])",
        "float(pitch_err[k]), float(pitch_err[k])",
        ("test/sim/world/test_sensors.py::test_the_accelerometer_on_a_terrain_errs_on_both_axes_independently",
         "test/sim/world/test_sensors.py::test_the_plane_s_white_tilt_noise_is_on_both_body_axes"),
    ),
    Mutation(
        "evidence-tilt-white-dropped", "the soil-evidence study's analytic tilt error without the white noise of the body axes",
        "rover_sim/studies/soil_evidence.py",
        "        return white * np.eye(2) + drift * to_body @ to_body.T\n",
        "        return drift * to_body @ to_body.T\n",
        ("test/sim/studies/test_soil_evidence.py::test_tilt_error_covariance_is_the_simulated_accelerometer_s",),
    ),
    Mutation(
        "plane-drift-along-y", "a plane's slope error drifting along world +Y on every seed (the one slope's axis)",
        "rover_sim/world/sensors.py",
        "    drift_azimuth = float(roll_rng.uniform(0.0, 2.0 * math.pi))",
        "    drift_azimuth = 0.0 * float(roll_rng.uniform(0.0, 2.0 * math.pi)) + math.pi / 2",
        ("test/sim/world/test_sensors.py::test_the_plane_s_slope_error_drifts_along_a_world_fixed_random_direction",),
    ),
    Mutation(
        "world-speed-loop-on-truth", "the world guidance closes its speed loop on the true speed (the wheel rates carry the slip)",
        "rover_sim/world/world_traverse.py",
        "return Command(self._turn(delta), wheel_rate=speed / self.rover.wheel_radius)",
        "return Command(self._turn(delta), target_speed=speed)",
        ("test/sim/world/test_world_traverse.py::test_wheel_rates_are_open_loop_and_carry_no_slip",),
    ),
    # --- evaluation and launch ------------------------------------------------------------------
    Mutation(
        "rerun-diff-ignores-yaw", "rerun-vs-recorded difference without the heading", METRICS,
        "d[:, 2] = _wrap(d[:, 2])",
        "d[:, 2] = 0.0 * d[:, 2]",
        ("test/evaluation/test_evaluate.py::test_rerun_equals_library_estimators",),
    ),
    Mutation(
        "launch-wait-count", "the simulator waits for a subscriber the launch never starts", LAUNCH,
        '"wait_for_subscribers": 2',
        '"wait_for_subscribers": 3',
        ("test/test_launch.py::test_the_simulator_waits_for_the_other_nodes_and_its_exit_ends_the_launch",),
    ),
    # --- estimators (the EKF of rover_slip_loc/estimation/estimators.py) ------------------------
    Mutation(
        "cov-no-fpft", "covariance not propagated: F P F^T replaced by P", ESTIMATORS,
        "cov = f @ p @ np.swapaxes(f, 1, 2) + np.diag(q)",
        "cov = p[:, :n, :n] + np.diag(q)",
        (f"{T_EST}::test_straight_line_covariance_equals_the_hand_derived_one",
         f"{T_EST}::test_covariance_covers_the_error_over_seeds"),
    ),
    Mutation(
        "cov-cross-term-sign", "F's heading-to-position term with the wrong sign", ESTIMATORS,
        "f[:, 0, 2] = -0.5 * dt * (u * (s0 + s1) + v * (c0 + c1))",
        "f[:, 0, 2] = 0.5 * dt * (u * (s0 + s1) + v * (c0 + c1))",
        (f"{T_EST}::test_straight_line_covariance_equals_the_hand_derived_one",),
    ),
    Mutation(
        "heading-process-noise", "dead reckoning's yaw rate (the gyro) without the gyro's noise", ESTIMATORS,
        "noise[:, 2, 2] = self.noise.gyro_sigma**2",
        "noise[:, 2, 2] = 0.0",
        (f"{T_EST}::test_straight_line_covariance_equals_the_hand_derived_one",
         f"{T_EST}::test_covariance_covers_the_error_over_seeds"),
    ),
    Mutation(
        "euler-for-trapezoid", "position integrated by Euler (start heading) instead of the trapezoidal rule", ESTIMATORS,
        "new[:, 0] += 0.5 * dt * (u * (c0 + c1) - v * (s0 + s1))\n        new[:, 1] += 0.5 * dt * (u * (s0 + s1) + v * (c0 + c1))\n",
        "new[:, 0] += dt * (u * c0 - v * s0)\n        new[:, 1] += dt * (u * s0 + v * c0)\n",
        (f"{T_EST}::test_position_integration_on_a_circle_is_second_order",),
    ),
    Mutation(
        "heading-gain-1", "absolute heading update with gain 1 (the measurement replaces the prediction)", ESTIMATORS,
        "_scalar_update(new, cov, h, innovation, self.noise.heading_sigma**2, self.consider_states)",
        "_scalar_update(new, cov, h, innovation, 0.0, self.consider_states)",
        (f"{T_EST}::test_heading_update_is_the_inverse_variance_weighted_mean",),
    ),
    Mutation(
        "drop-model-yaw", "slip correction without the model's yaw rate (r of the balance replaced by 0)", ESTIMATORS,
        "w0 = np.array([[s.u, s.v, s.r] for s in states])",
        "w0 = np.array([[s.u, s.v, 0.0] for s in states])",
        (f"{T_EST}::test_gyro_and_model_yaw_rates_fuse_by_their_variances",
         f"{T_EST}::test_exact_model_without_noise_follows_the_truth"),
    ),
    Mutation(
        "drop-gyro-update", "slip correction without the gyro update (the model's yaw rate alone)", ESTIMATORS,
        "        if fuse_gyro:\n",
        "        if False:\n",
        (f"{T_EST}::test_gyro_and_model_yaw_rates_fuse_by_their_variances",),
    ),
    Mutation(
        "soil-bias-dropped", "the soil error's bias states not coupled into the velocity (overconfident covariance)", ESTIMATORS,
        "jac[:, :, i_soil] = sens[:, :, 2:]",
        "jac[:, :, i_soil] = 0.0 * sens[:, :, 2:]",
        (f"{T_EST}::test_soil_error_bias_covers_a_mismodelled_soil",),
    ),
    # --- drive torque (issue 13) ---------------------------------------------------------------
    Mutation(
        "torque-flat-part-dropped", "the drive torque without the flat part's shear", KERNEL,
        "torque += r * rb * theta1 * fx_flat",
        "torque += 0.0 * fx_flat",
        (f"{T_TORQUE}::test_motor_power_is_drawbar_power_plus_dissipation",
         f"{T_TERRA}::test_fast_quadrature_agrees_with_adaptive_reference"),
    ),
    Mutation(
        "effort-reads-velocity", "the reader takes the drive joints' velocity for their torque", "rover_slip_loc/estimation/inputs.py",
        '        torques = drive("effort")\n',
        '        torques = drive("velocity")\n',
        ("test/ros/test_conversions_torque.py::test_torques_ride_in_the_drive_joints_effort_and_come_back_exactly",),
    ),
    # --- soil bank (issue 13) ------------------------------------------------------------------
    Mutation(
        "bank-spread-dropped", "the models' spread left out of the bank's covariance", "rover_slip_loc/estimation/soil_bank.py",
        "offsets[:, i] = p.mean - mixed.mean",
        "offsets[:, i] = 0.0 * p.mean",
        ("test/estimation/test_soil_bank.py::test_the_models_spread_enters_the_covariance",),
    ),
    Mutation(
        "bank-no-evidence", "the residuals' log-likelihoods never reach the weights", "rover_slip_loc/estimation/soil_bank.py",
        "increment[active] = log_l",
        "increment[active] = mixture",
        ("test/estimation/test_soil_bank.py::test_gyro_identifies_the_soil_across_a_slope_and_not_on_level_ground",
         "test/estimation/test_soil_bank.py::test_torques_identify_a_soil_of_other_bearing_only_when_on"),
    ),
    Mutation(
        "bank-evidence-frozen", "old evidence never fades with the distance", "rover_slip_loc/estimation/soil_bank.py",
        "self.log_evidence = math.exp(-abs(distance) / self.evidence_length) * self.log_evidence",
        "self.log_evidence = self.log_evidence",
        ("test/estimation/test_soil_bank.py::test_evidence_fades_with_the_distance_even_while_one_soil_runs",),
    ),
    Mutation(
        "member-rim-speed-own", "each soil's own filter keeps its own rim speed, started at 0", "rover_slip_loc/estimation/soil_bank.py",
        "        self._share_rim_speed(i, bias)\n",
        "",
        ("test/estimation/test_soil_bank.py::test_the_bank_gathers_the_evidence_its_residuals_carry",),
    ),
    Mutation(
        "torque-rim-jacobian", "the torques' Jacobian in the rim speed through the balance only (not 0)", "rover_slip_loc/estimation/soil_bank.py",
        '            h_tau[:, index_of["rim_speed"] - 3] = 0.0\n',
        "            pass\n",
        ("test/estimation/test_soil_bank.py::test_torques_tell_table_2_soils_apart_no_better_than_chance",),
    ),
    Mutation(
        "evidence-mean-halved", "the analytic evidence counts half the residual mean's term", "rover_slip_loc/estimation/soil_evidence.py",
        "+ float(mean @ np.linalg.solve(s, mean)))",
        "+ 0.5 * float(mean @ np.linalg.solve(s, mean)))",
        ("test/estimation/test_soil_bank.py::test_evidence_analytic_agrees_with_monte_carlo",),
    ),
    Mutation(
        "map-lookup-weights", "the map's expectation over the position weighs its centre node as 1 (not 2/3)", "rover_slip_loc/estimation/soil_bank.py",
        "(0.0, 2.0 / 3.0)",
        "(0.0, 1.0)",
        ("test/estimation/test_soil_bank.py::test_the_map_is_looked_up_over_the_position_uncertainty",),
    ),
    Mutation(
        "rim-speed-held-walks", "the rim-speed IMM's held mode walks like the changing one (the rate forgotten)", ESTIMATORS,
        "for j, walk_var in enumerate((0.0, (self._run_uncertainty[\"set_point_rate\"] * dt) ** 2)):",
        "for j, walk_var in enumerate(((self._run_uncertainty[\"set_point_rate\"] * dt) ** 2,) * 2):",
        (f"{T_EST}::test_held_rim_speed_is_the_mean_of_every_period_and_follows_a_set_point_change",),
    ),
    Mutation(
        "tilt-oscillator-frozen", "the tilt drift's oscillator states not rotated (a random constant instead)", ESTIMATORS,
        "                f[:, a:a + 2, a:a + 2] = [[c, s], [-s, c]]\n                new[:, a], new[:, a + 1] = c * z[:, a] + s * z[:, a + 1], -s * z[:, a] + c * z[:, a + 1]\n",
        "                pass\n",
        (f"{T_EST}::test_tilt_drift_oscillator_rotates_with_the_drift_period",),
    ),
    Mutation(
        "covariance-short-form", "the scalar update's covariance in the short form (I - K h) P, not Joseph's",
        "rover_slip_loc/estimation/estimators.py",
        "    p = i_kh @ p @ np.swapaxes(i_kh, -1, -2) + variance[..., None, None] * (gain[..., :, None] * gain[..., None, :])\n",
        "    p = i_kh @ p\n",
        ("test/estimation/test_estimators.py::test_the_scalar_update_gives_the_error_covariance_for_any_gain",),
    ),
    Mutation(
        "step-unguarded", "a filter step whose covariance is not PSD is published, not refused",
        "rover_slip_loc/estimation/estimators.py",
        "            refused = {**self._refused, **self.check(estimates)}\n",
        "            refused = dict(self._refused)\n",
        ("test/estimation/test_estimators.py::test_a_step_that_would_break_the_covariance_is_refused_and_the_estimate_kept",),
    ),
    Mutation(
        "warm-start-reversal", "the balance warm-starts from the old direction of travel after the wheels reverse",
        "rover_slip_loc/physics/quasi_static.py",
        "        if scale > 0.0:\n            x[b] = solver._last * scale\n",
        "        if solver._last is not None:\n            x[b] = solver._last * abs(scale)\n",
        ("test/physics/test_quasi_static.py::test_a_warm_start_across_a_reversal_reaches_the_cold_start_balance",
         "test/estimation/test_measurement_stream.py::test_the_wheels_reversing_give_a_balanced_prior_not_a_broken_covariance"),
    ),
    Mutation(
        "wheel-spread-unchecked", "no check of one wheel parting from the others (rigid chassis)",
        "rover_slip_loc/estimation/limits.py",
        "        if spread.max() > self.max_wheel_rate_spread:\n",
        "        if False:\n",
        ("test/estimation/test_measurement_stream.py::test_one_wheel_spun_backwards_never_breaks_the_covariance",),
    ),
    Mutation(
        "no-zero-rule", "inputs below zero_below are used as they are (subnormals reach the filters)",
        "rover_slip_loc/estimation/limits.py",
        "        return np.where(np.abs(values) < self.zero_below, 0.0, values)\n",
        "        return values\n",
        ("test/estimation/test_limits.py::test_numbers_below_zero_below_are_read_as_zero_and_the_rest_unchanged",
         "test/estimation/test_measurement_stream.py::test_rates_no_encoder_resolves_are_read_as_zero"),
    ),
    Mutation(
        "jump-unconfirmed", "a jump is taken on its first sample (a stray pair resets or holds a gap)",
        "rover_slip_loc/estimation/periods.py",
        "JUMP_PERSISTS = 2\n",
        "JUMP_PERSISTS = 1\n",
        ("test/estimation/test_measurement_stream.py::test_one_stray_pair_on_both_topics_is_dropped_never_a_reset",),
    ),
    Mutation(
        "period-merge-length", "a period merged over a gap of whole periods averaged over one period only",
        "rover_slip_loc/estimation/periods.py",
        "        self.span += 1\n",
        "        self.span = 1\n",
        ("test/estimation/test_periods.py::test_a_common_gap_of_whole_periods_is_one_longer_period",),
    ),
    Mutation(
        "jump-rule-off", "a sample far behind or ahead of its stream is integrated as it comes (no jump run)",
        "rover_slip_loc/estimation/periods.py",
        "(s < st.newest - self.max_gap_s or s > max(st.newest, other.newest) + self.max_gap_s)",
        "False",
        ("test/estimation/test_periods.py::test_a_stray_sample_or_pair_is_dropped_and_the_periods_are_untouched",
         "test/estimation/test_periods.py::test_a_jump_back_of_both_streams_that_persists_starts_afresh"),
    ),
    Mutation(
        "force-held-one-period", "a merged period's mean specific force divided by one period, not its length (R5)",
        "rover_slip_loc/estimation/periods.py",
        "        return yaw / T, (fx / T, fy / T, fz / T), self.heading\n",
        "        return yaw / T, (fx / self.T, fy / self.T, fz / self.T), self.heading\n",
        ("test/estimation/test_periods.py::test_a_gap_shorter_than_the_timeout_is_bridged_across_periods",),
    ),
    Mutation(
        "timeout-ignores-arrivals", "a topic timed out on message time alone, while its messages still arrive (R8)",
        "rover_slip_loc/estimation/periods.py",
        "        if self._now is None:\n            return True\n",
        "        if True:\n            return True\n",
        ("test/estimation/test_periods.py::test_a_backlog_delivering_one_topic_ahead_is_no_silence_where_arrivals_are_known",),
    ),
    Mutation(
        "refused-period-uncounted", "the messages of a refused period are neither used nor counted",
        "rover_slip_loc/estimation/measurement_stream.py",
        "        self._rejected[reason] += samples\n",
        "",
        ("test/estimation/test_measurement_stream.py::test_a_period_of_absurd_wheel_rates_is_refused_and_its_messages_counted",),
    ),
    # --- a rover's own IMU frame and mounting (issue 19) ---------------------------------------
    Mutation(
        "imu-force-unrotated", "the specific force read in the IMU's frame, not rotated into base_link",
        "rover_slip_loc/estimation/inputs.py",
        "        force = rotation @ force\n",
        "        force = force\n",
        ("test/estimation/test_inputs_imu_mounting.py::test_a_rotated_imu_gives_the_aligned_imus_period_measurements",),
    ),
    Mutation(
        "imu-frame-unchecked", "an IMU in another frame than configured is read as if mounted as configured",
        "rover_slip_loc/estimation/inputs.py",
        "    if frame and msg.header.frame_id != frame:\n",
        "    if False:\n",
        ("test/estimation/test_inputs_imu_mounting.py::test_an_imu_in_another_frame_is_counted_wrong_frame_with_one_clear_line",),
    ),
    Mutation(
        "start-at-first-close", "a sensor-rate run starts the filters at the first period's end, its motion lost",
        "rover_slip_loc/estimation/measurement_stream.py",
        "        begin = gap is None and start is not None and start < m.stamp\n",
        "        begin = False\n",
        ("test/estimation/test_stream_sensor_rate.py::test_sensor_rate_streams_give_the_estimates_of_their_period_means",),
    ),
    # --- odometry between period closes (issue 19) ---------------------------------------------
    Mutation(
        "propagation-velocity-certain", "the propagated covariance leaves out the velocity's uncertainty",
        "rover_slip_loc/estimation/propagation.py",
        "    cov = f @ estimate.covariance @ f.T + g @ velocity_cov @ g.T\n",
        "    cov = f @ estimate.covariance @ f.T\n",
        ("test/estimation/test_propagation.py::test_the_covariance_is_the_spread_of_propagated_samples",),
    ),
    Mutation(
        "propagation-no-shrink", "the noisy wheel increments taken at face value (the drive ratio not shrunk by its noise)",
        "rover_slip_loc/estimation/propagation.py",
        "        gain = DRIVE_CHANGE_SIGMA**2 / (DRIVE_CHANGE_SIGMA**2 + rho_variance)\n",
        "        gain = 1.0\n",
        ("test/estimation/test_propagation.py::test_noisy_encoders_shrink_the_ratio_to_one_by_its_variance",),
    ),
    Mutation(
        "propagation-heading-frozen", "the propagated pose moves along the last heading, not the arc",
        "rover_slip_loc/estimation/propagation.py",
        "    psi0, psi1 = estimate.psi, estimate.psi + r * tau\n",
        "    psi0, psi1 = estimate.psi, estimate.psi\n",
        ("test/estimation/test_propagation.py::test_an_unchanged_drive_carries_the_last_twist_along_an_arc",),
    ),
    Mutation(
        "interim-noise-unscaled", "a preview of part of a period takes the velocity prior's white noise of a whole period",
        "rover_slip_loc/estimation/estimators.py",
        "        p[:, n:, n:] = gp @ np.swapaxes(g, 1, 2) + self._noise_scale * prior.noise + np.diag(np.square(VELOCITY_FLOOR))\n",
        "        p[:, n:, n:] = gp @ np.swapaxes(g, 1, 2) + prior.noise + np.diag(np.square(VELOCITY_FLOOR))\n",
        ("test/estimation/test_estimators.py::test_a_preview_of_part_of_a_period_takes_its_white_noise_scaled",),
    ),
    Mutation(
        "batch-one-gyro", "every run of a batch fuses the first run's gyro",
        ESTIMATORS,
        "            z, p = _scalar_update(z, p, h, ms.yaw_rate - z @ h,",
        "            z, p = _scalar_update(z, p, h, ms.yaw_rate[0] - z @ h,",
        ("test/estimation/test_estimators_batch.py::test_a_batch_equals_its_runs_stepped_one_at_a_time",),
    ),
    Mutation(
        "batch-one-soil", "the contact kernel puts every wheel of a batch on the first model's soil",
        KERNEL,
        "        row = which[i]\n",
        "        row = 0\n",
        (f"{T_ROVER}::test_a_batch_of_points_on_many_soils_is_each_point_alone",
         "test/estimation/test_estimators_batch.py::test_a_batch_equals_its_runs_stepped_one_at_a_time"),
    ),
    Mutation(
        "batch-shared-warm-start", "the solvers of a batch warm-start from the first problem's last balance",
        "rover_slip_loc/physics/quasi_static.py",
        "    for b, solver in enumerate(solvers):\n        # Forces depend",
        "    for solver in solvers[1:]:\n        solver._last, solver._jacobian = solvers[0]._last, solvers[0]._jacobian\n"
        "    for b, solver in enumerate(solvers):\n        # Forces depend",
        ("test/physics/test_quasi_static.py::test_a_batch_of_solvers_takes_each_solvers_own_iterates",),
    ),
    Mutation(
        "keep-runs-prior-models", "a batch that runs leave keeps the first runs' soil sensitivities, not its remaining runs'",
        ESTIMATORS,
        "        self._prior_models = [self._prior_models[4 * b + j] for b in keep for j in range(4)]\n",
        "        self._prior_models = self._prior_models[:4 * len(keep)]\n",
        ("test/estimation/test_estimators_batch.py::test_a_batch_equals_its_runs_stepped_one_at_a_time",),
    ),
    Mutation(
        "keep-runs-uncertainty", "a batch that runs leave keeps the first runs' tolerances and set-point rates",
        ESTIMATORS,
        "        self._run_uncertainty = {name: value[keep] for name, value in self._run_uncertainty.items()}\n",
        "        self._run_uncertainty = {name: value[:len(keep)] for name, value in self._run_uncertainty.items()}\n",
        ("test/estimation/test_estimators_batch.py::test_a_batch_equals_its_runs_stepped_one_at_a_time",),
    ),
    Mutation(
        "preview-commits", "a preview leaves its step's state in the filter (the next close changes)",
        "rover_slip_loc/estimation/estimators.py",
        "        if refused or not commit:\n            self._restore(saved, warm if not commit else None)\n",
        "        if refused:\n            self._restore(saved, warm if not commit else None)\n",
        ("test/estimation/test_estimators.py::test_a_preview_gives_the_step_and_leaves_the_filter_as_it_was",
         "test/estimation/test_soil_bank.py::test_a_preview_leaves_the_bank_as_it_was"),
    ),
    Mutation(
        "interim-unused", "the propagated estimate always carried from the last close (interim updates computed, not used)",
        "rover_slip_loc/estimation/measurement_stream.py",
        "        interim = self._interim_update(open_period)\n",
        "        interim = self._interim_update(open_period) and None\n",
        ("test/estimation/test_stream_sensor_rate.py::test_interim_updates_spread_the_correction_and_leave_the_closes_as_they_were",),
    ),
    Mutation(
        "tilt-white-rotated", "the sensor-rate accelerometer's per-sample white noise as a rotation (the period mean shortened)",
        "rover_sim/world/sensors.py",
        "        force = -(v + roll_white[:, None] * e_x_cross + pitch_white[:, None] * e_y_cross)\n",
        "        force = -tilted_many(v, roll_white, pitch_white)\n",
        ("test/sim/world/test_sensor_rate.py::test_period_means_have_the_method_sigmas",),
    ),
    Mutation(
        "period-means-unpinned", "the sensor-rate noise left free of the 60 s epochs' draws of the seed (an unpaired comparison)",
        "rover_sim/world/sensors.py",
        "                values[1:] += a[:, None] * ((target - free - a @ values[1:]) / (a @ a))\n",
        "                pass\n",
        ("test/sim/studies/test_localization_study.py::test_sensor_rate_path_carries_the_epochs_noise_of_the_seed",),
    ),
    Mutation(
        "campaign-one-distance", "the campaign's pooled share of distance taken against the first run's distance for every run",
        "rover_sim/studies/localization_study.py",
        "        pct = 100.0 * finals / distance\n",
        "        pct = 100.0 * finals / distance[0]\n",
        ("test/sim/studies/test_localization_campaign.py::test_the_campaign_pools_every_run_of_every_route",
         "test/sim/studies/test_localization_campaign.py::test_pooled_summary_takes_each_run_s_share_of_its_own_distance"),
    ),
]


@dataclass
class Outcome:
    mutation: Mutation
    applies: bool
    caught_by: list[str]  # named tests that failed, "test_x (failed/cases)"
    suite_failures: list[str]  # with --full: every failing test function of the suite
    seconds: float
    note: str = ""

    @property
    def caught(self) -> bool:
        return self.applies and bool(self.caught_by)


def apply_once(text: str, mutation: Mutation) -> str | None:
    """The mutated text, or None when the snippet does not occur exactly once."""
    if text.count(mutation.find) != 1:
        return None
    return text.replace(mutation.find, mutation.replace)


def make_scratch(root: Path) -> Path:
    """A copy of the working tree (uncommitted edits included) under ``root``, without IGNORED."""
    tree = root / "tree"
    shutil.copytree(REPO, tree, ignore=IGNORED, copy_function=shutil.copy2)
    return tree


def environment(tree: Path, numba_cache: Path) -> dict[str, str]:
    """The scratch tree first on the path (also for subprocesses the tests start)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["NUMBA_CACHE_DIR"] = str(numba_cache)  # a mutated kernel compiles into its own cache
    env["MPLBACKEND"] = "Agg"
    return env


def base_id(node_id: str) -> str:
    """The test function's id without its parameters: ``path::test_x[a-b]`` -> ``path::test_x``."""
    return node_id.split("[", 1)[0]


def run_pytest(tree: Path, tests: list[str], env: dict[str, str], report: Path) -> tuple[int, dict[str, list[int]], str]:
    """Run pytest in ``tree``: (exit code, {test function id: [failed cases, cases]}, output tail)."""
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
               f"--junitxml={report}", *tests]
    try:
        result = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True, timeout=PER_MUTATION_TIMEOUT_S)
    except subprocess.TimeoutExpired:  # a hang fails CI too: count it, say so
        report.unlink(missing_ok=True)
        return -1, {f"(pytest timed out after {PER_MUTATION_TIMEOUT_S} s)": [1, 1]}, ""
    cases: dict[str, list[int]] = {}
    if report.is_file():
        for case in ElementTree.parse(report).getroot().iter("testcase"):
            # junit's classname is the node id's path with dots: test.physics.test_x -> test/physics/test_x.py
            node = base_id(case.get("classname", "").replace(".", "/") + ".py::" + case.get("name", ""))
            counts = cases.setdefault(node, [0, 0])
            counts[1] += 1
            if case.find("failure") is not None or case.find("error") is not None:
                counts[0] += 1
        report.unlink()
    return result.returncode, cases, (result.stdout + result.stderr)[-3000:]


def failures(cases: dict[str, list[int]]) -> list[str]:
    """``test_x (k/n)`` for every test function with k > 0 failing of its n cases."""
    return [f"{short(node)} ({failed}/{total})" if total > 1 else short(node)
            for node, (failed, total) in cases.items() if failed]


def check_imports_from(tree: Path, env: dict[str, str]) -> None:
    """The scratch copy, not the installed working tree, is what the tests import."""
    probe = subprocess.run([sys.executable, "-c", "import rover_slip_loc, rover_sim; print(rover_slip_loc.__file__); print(rover_sim.__file__)"],
                           cwd=tree, env=env, capture_output=True, text=True, check=True)
    for line in probe.stdout.split():
        if not Path(line).resolve().is_relative_to(tree.resolve()):
            raise SystemExit(f"mutation_check: the scratch copy imports {line}, not its own packages")


def short(node_id: str) -> str:
    return node_id.split("::", 1)[-1]


def markdown(outcomes: list[Outcome], full: bool) -> str:
    head = "| mutation | file | what | caught by (named tests that fail) |" + (" failing tests in the whole suite |" if full else "")
    rule = "|---|---|---|---|" + ("---|" if full else "")
    rows = [head, rule]
    for o in outcomes:
        m = o.mutation
        caught = ", ".join(f"`{t}`" for t in o.caught_by) if o.caught else ("**does not apply**" if not o.applies else "**SURVIVED**")
        row = f"| `{m.name}` | `{m.path}` | {m.what} | {caught} |"
        if full:
            row += f" {len(o.suite_failures)}: " + ", ".join(f"`{t}`" for t in o.suite_failures) + " |"
        rows.append(row)
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mutation_check", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutations")
    parser.add_argument("--full", action="store_true", help="also run the whole suite against each mutation (slow)")
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    parser.add_argument("--markdown", action="store_true", help="print the result table as Markdown")
    args = parser.parse_args(argv)
    names = [m.name for m in MUTATIONS]
    if len(set(names)) != len(names):
        parser.error("MUTATIONS holds a name twice")
    if args.only:
        unknown = sorted(set(args.only) - set(names))
        if unknown:
            parser.error(f"unknown mutation(s) {', '.join(unknown)}; known: {', '.join(names)}")
    selected = [m for m in MUTATIONS if not args.only or m.name in args.only]
    if args.list:
        for m in selected:
            print(f"{m.name:24} {m.path:40} {m.what}")
        return 0

    outcomes: list[Outcome] = []
    with tempfile.TemporaryDirectory(prefix="mutation_check_") as scratch:
        root = Path(scratch)
        tree = make_scratch(root)
        env = environment(tree, root / "numba_original")
        check_imports_from(tree, env)
        # Every snippet must apply before anything runs; the named tests must pass unmutated.
        named = sorted({t for m in selected for t in m.tests})
        print(f"baseline: {len(named)} named tests on the unmutated copy ...", flush=True)
        code, cases, tail = run_pytest(tree, named, env, root / "report.xml")
        missing = [t for t in named if base_id(t) not in cases]
        if code != 0 or missing:
            print(tail)
            print(f"mutation_check: on the unmutated code, failing: {failures(cases) or '-'}; not found: {missing or '-'}")
            return 1
        for m in selected:
            start = time.monotonic()
            target = tree / m.path
            text, stat = target.read_text(), target.stat()
            mutated = apply_once(text, m)
            if mutated is None:
                count = text.count(m.find)
                outcomes.append(Outcome(m, False, [], [], 0.0, f"snippet occurs {count} times in {m.path}"))
                print(f"{m.name}: DOES NOT APPLY (snippet occurs {count} times in {m.path})", flush=True)
                continue
            target.write_text(mutated)
            mutation_env = environment(tree, root / f"numba_{m.name}") if m.path == KERNEL else env
            try:
                _, cases, tail = run_pytest(tree, list(m.tests), mutation_env, root / "report.xml")
                suite_failures: list[str] = []
                if args.full:
                    _, suite_cases, _ = run_pytest(tree, [], mutation_env, root / "report.xml")
                    suite_failures = failures(suite_cases)
            finally:
                # The tested text back (not the live tree's, which may have moved on), with its
                # timestamp: numba's cache key.
                target.write_text(text)
                os.utime(target, ns=(stat.st_atime_ns, stat.st_mtime_ns))
            outcome = Outcome(m, True, failures(cases), suite_failures, time.monotonic() - start)
            if not outcome.caught and not cases:
                outcome.note = tail[-500:]  # nothing ran: say why
                print(outcome.note)
            outcomes.append(outcome)
            verdict = "caught by " + ", ".join(outcome.caught_by) if outcome.caught else "SURVIVED"
            extra = f"; {len(suite_failures)} failing in the whole suite" if args.full else ""
            print(f"{m.name}: {verdict}{extra} ({outcome.seconds:.0f} s)", flush=True)

    caught = sum(o.caught for o in outcomes)
    print(f"\n{caught}/{len(outcomes)} mutations caught")
    if args.markdown:
        print()
        print(markdown(outcomes, args.full))
    return 0 if caught == len(outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())

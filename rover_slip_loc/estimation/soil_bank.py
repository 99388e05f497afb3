"""A bank of soil models for the slip-corrected EKF, mixed by a soil map and by the residuals
of the gyro and the wheel torques (issue 13 item 4; METHOD §7).

:class:`SoilBankOdometry` is :class:`~rover_slip_loc.estimation.estimators.SlipCorrectedOdometry`
with a set of candidate soils instead of one assumed soil. Per sample period ``(t_{k-1}, t_k]``:

1. **Prior weights.** The map gives the class probabilities ``pi_i`` at the estimated position
   (the pose at ``t_{k-1}``), averaged over that position's uncertainty (:meth:`SoilBankOdometry.map_prior`:
   near a patch's edge a position uncertain by metres may be on either side); the bank keeps a log-evidence ``lambda_i`` per soil from the
   residuals of the past periods. The weights of the period are
   ``w_i ∝ pi_i exp(lambda_i)``: Bayes' rule with the map as the prior of the class *at this
   place* and the residuals as its likelihood. Where the map is confident (``pi_i`` ≈ 1) the
   weights follow it unless the evidence against it is overwhelming; where it is uncertain or
   unknown (uniform ``pi``) they follow the evidence. The soil under the wheels changes along
   the way, so old evidence speaks less and less for the soil here: ``lambda`` decays with
   the distance driven, ``lambda <- exp(-d / L) lambda``, ``L = evidence_length`` (default
   20 m, shorter than the tens-of-metres patches of issue 13). We chose this over an
   interacting-multiple-model bank with one filter per soil because the soils share every
   state (pose, soil-error, tilt and gyro biases): one EKF with a mixed velocity prior keeps
   one covariance and one cost per soil of a quasi-static solve, and with one soil it *is*
   the slip-corrected filter, bit for bit. (The weights mixing a period are its prior
   weights; the period's residuals then update the evidence for the next, so no measurement
   is used twice within a period.)
2. **Models.** Each soil with ``w_i >= prune_below`` runs its quasi-static balance (Eqs. 10–11
   with ``du/dt = dv/dt = dr/dt = 0``) through ``SlipCorrectedOdometry.velocity_prior`` on the
   shared bias estimate: mean ``mu_i``, white covariance ``Q_i``, bias Jacobian ``B_i``
   (implicit-function sensitivities ``dw/dp = -A^-1 dF/dp``). Each soil has its own solver,
   so each warm-starts from its own previous balance. Soils below the threshold (default
   ``1e-3``) are skipped for the period: each holds less than ``prune_below`` of the mass, so
   the mixed mean moves by at most ``prune_below`` times the models' spread and the covariance
   by as much of the spread squared; the step then costs one balance instead of three (a
   confident map, benchmarks/bench_soil_bank.py). Their weights are renormalised away for the
   period and their evidence gets no news (below); they come back as soon as the map or the
   decaying evidence lifts them over the threshold.
3. **Mixture (moment matching).** ``mu = sum w_i mu_i``, ``B = sum w_i B_i``,
   ``Q = sum w_i [Q_i + (B_i - B) P_b (B_i - B)^T]`` (``P_b``: the bias states' covariance),
   and the spread of the means ``sum w_i (mu_i - mu)(mu_i - mu)^T`` through one *class
   indicator* state ``c_i`` per soil (the one-hot indicator of the soil under the wheels minus
   its probability): ``w = mu + B (b - b_hat) + D c + n``, ``D = [mu_i - mu]``,
   ``Cov(c) = diag(w) - w w^T``, so that the first period's ``Cov(w)`` is the exact mixture
   covariance ``sum w_i (B_i P_b B_i^T + Q_i + (mu_i - mu)(mu_i - mu)^T)``. The spread is
   not white: the soil under the wheels stays for tens of metres, and a wrong mix biases the
   speed and the yaw rate coherently, so ``c`` is Gauss–Markov in the distance driven
   (``phi = exp(-d / L)``, stationary covariance that of the period's weights) and the pose
   error it causes stays correlated with it (the final position then follows the law of total
   variance over the soils, ``test_the_models_spread_enters_the_covariance``). The
   indicators are *consider* states (Schmidt–Kalman): the gyro update leaves their estimate
   at 0, the weights (step 4) are what learns the class. Only a bank of two soils or more has
   them. The Jacobians' spread ``(B_i - B)`` is second order (bias times class) and stays white.
   The filter then runs as before (gyro update, Eq. 11 propagation).
4. **Evidence.** Each evaluated soil predicts what the sensors read: the gyro
   ``z_g = r_i + b_g + e_g`` and, where the measurement carries ``wheel_torques`` and
   ``torque_evidence`` is on, the six drive torques ``tau_i`` of its contact solutions at its
   balance. Its residual ``e_i = z - h_i`` has the covariance
   ``S_i = H_i P_b H_i^T + G_i N G_i^T + R`` (:meth:`SoilBankOdometry.predict`): ``H_i`` the
   prediction's Jacobian in the bias states (torques: ``dtau/dp = dtau/dp|_w + dtau/dw dw/dp``,
   the second through the balance's implicit-function sensitivities), ``G_i`` its sensitivity
   to the white inputs (the wheel-rate scale: ``dw/ds = w`` and ``dtau/ds = 0`` since the
   contact forces depend on speed ratios only; the tilt's white noise), ``R`` the gyro's and
   the torque sensor's white variances. The torque sensors' per-wheel scale errors ``sigma``
   (constants of 1-sigma ``s``) add ``H_s sigma``, ``H_s = diag(tau)`` at the measured torques
   (the same for every soil: at each soil's prediction their variance would favour the soil
   predicting the larger torque).
   Each soil keeps its own estimate ``(b_i, sigma_i, P_i)`` of the bias states and the scale
   errors given its class (a small Kalman filter on its residuals, same dynamics as the shared
   biases, the scale errors constant; the rim-speed state, a value the encoders measure and no
   soil's bias, is the shared filter's): its innovation ``e_i = z - h_i - H_i (b_i - b) - H_s sigma_i``
   has ``S_i = [H_i H_s] P_i [H_i H_s]^T + G_i N G_i^T + R``, and
   ``lambda_i += log N(e_i; 0, S_i)`` before the update. The log-likelihoods then add up to
   each class's marginal likelihood: a constant soil error within the tolerance, or a torque
   scale error, is learned once per class, not counted against it every period (which made a
   bank on mismodelled soils confidently wrong, and the torques move the weights where they
   carry no information). A pruned soil gets the log-likelihood of the mixture,
   i.e. no evidence for or against it.
   How much evidence each sensor carries where: :mod:`rover_slip_loc.estimation.soil_evidence`
   and the table in docs/localization.md.

With one soil (the default map) every weight is 1 and the filter equals
``SlipCorrectedOdometry`` on that soil. Units SI; torques [N m], positive driving forward.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from rover_slip_loc.errors import ConfigError, RoverSlipLocError
from rover_slip_loc.estimation.estimators import (
    FD_GRAVITY,
    FD_REL,
    FD_VELOCITY,
    SOIL_PARAMETERS,
    VELOCITY_FLOOR,
    Bias,
    FilterNoise,
    Measurement,
    ModelUncertainty,
    PlanarKalmanFilter,
    SlipCorrectedOdometry,
    VelocityPrior,
    _tilt_axes,
)
from rover_slip_loc.physics.config import Rover, Soil
from rover_slip_loc.physics.rover_model import RoverModel
from rover_slip_loc.physics.terramechanics import ContactOptions

SoilPrior = Callable[[float, float], Mapping[str, float]]
"""The map's class probabilities at a position ``(x, y)`` [m]: soil name -> probability, sum 1
(``SoilMap.soil_probabilities`` of issue 13 item 3, or any callable of that signature)."""

PRUNE_BELOW = 1e-3  # default: a soil whose period weight is below this is not evaluated
EVIDENCE_LENGTH = 20.0  # [m] default: the residual evidence decays as exp(-distance / this)
CHANNELS = ("gyro", "torque", "both")  # which residuals weigh the soils
# The 3-point Gauss–Hermite rule of a standard normal: (node, weight).
GAUSS_HERMITE_3 = ((-math.sqrt(3.0), 1.0 / 6.0), (0.0, 2.0 / 3.0), (math.sqrt(3.0), 1.0 / 6.0))
CLASS_FLOOR = 1e-6  # sigma floor of the class indicators, keeps their covariance positive definite


def single_soil_prior(name: str) -> SoilPrior:
    """The map of a uniform world: ``name`` everywhere with probability 1."""
    return lambda x, y: {name: 1.0}


@dataclass(frozen=True)
class SoilPrediction:
    """One soil's model of one period: its velocity prior and what it predicts the sensors read.

    measured, predicted (k,): the gyro's yaw rate [rad/s] and, where used, the six drive torques
    [N m]. jacobian (k, m): d predicted / d bias states. input_jacobian (k, 3): d predicted / d
    the white inputs (relative wheel-rate scale, tilt roll and pitch [rad]), whose variances
    are input_variance (3,). sensor_variance (k,): the gyro's and the torque sensor's white
    noise (the gyro's with the velocity floor). scale_jacobian (k, 6): d measured / d the six
    torque sensors' relative scale errors (``diag(tau)`` in the torque rows, 0 in the gyro's),
    constants of 1-sigma ``scale_sigma``."""

    prior: VelocityPrior
    measured: np.ndarray
    predicted: np.ndarray
    jacobian: np.ndarray
    input_jacobian: np.ndarray
    input_variance: np.ndarray
    sensor_variance: np.ndarray
    scale_jacobian: np.ndarray | None = None
    scale_sigma: float = 0.0

    @property
    def white(self) -> np.ndarray:
        """The residual's white covariance (k, k): ``G N G^T + R``."""
        g = self.input_jacobian
        return (g * self.input_variance) @ g.T + np.diag(self.sensor_variance)

    @property
    def scale_covariance(self) -> np.ndarray:
        """What the torque scale errors at their prior add to one period's residual (k, k):
        ``s^2 H_s H_s^T`` (0 without torques)."""
        if self.scale_jacobian is None:
            return np.zeros((len(self.measured), len(self.measured)))
        return self.scale_sigma**2 * self.scale_jacobian @ self.scale_jacobian.T

    def channel(self, name: str) -> SoilPrediction:
        """The rows that channel ``name`` uses: ``gyro`` (row 0), ``torque`` (rows 1-6) or
        ``both``; a torque channel needs a prediction made with torques."""
        if name not in CHANNELS:
            raise ConfigError(f"channel = {name!r}: allowed values are {', '.join(CHANNELS)}")
        if name != "gyro" and len(self.measured) < 7:
            raise ConfigError(f"channel {name!r} needs measurements with wheel_torques")
        rows = {"gyro": slice(0, 1), "torque": slice(1, None), "both": slice(0, None)}[name]
        return replace(self, measured=self.measured[rows], predicted=self.predicted[rows], jacobian=self.jacobian[rows],
                       input_jacobian=self.input_jacobian[rows], sensor_variance=self.sensor_variance[rows],
                       scale_jacobian=None if self.scale_jacobian is None else self.scale_jacobian[rows])

    def residual_covariance(self, bias_covariance: np.ndarray) -> np.ndarray:
        """One period's ``S = H P_b H^T + s^2 H_s H_s^T + G N G^T + R`` (k, k) for the bias
        states' covariance ``P_b`` (m, m), the torque scale errors at their prior."""
        return self.jacobian @ bias_covariance @ self.jacobian.T + self.scale_covariance + self.white

    def log_likelihood(self, bias_covariance: np.ndarray) -> float:
        """``log N(measured - predicted; 0, S)`` [nats]."""
        return gaussian_log_density(self.measured - self.predicted, self.residual_covariance(bias_covariance))


def gaussian_log_density(e: np.ndarray, s: np.ndarray) -> float:
    """``log N(e; 0, S)`` for a residual ``e`` (k,) of covariance ``S`` (k, k) (Cholesky)."""
    chol = np.linalg.cholesky(s)
    z = np.linalg.solve(chol, e)
    return float(-0.5 * z @ z - np.sum(np.log(np.diag(chol))) - 0.5 * len(e) * math.log(2.0 * math.pi))


class _Member:
    """One candidate soil: a slip-corrected filter used only for its velocity prior (its own
    solver: its own warm start) and the models for its torque sensitivities."""

    def __init__(self, rover: Rover, soil: Soil, initial_pose, contact_options, noise, uncertainty) -> None:
        self.soil = soil
        self.odometry = SlipCorrectedOdometry(rover, soil, initial_pose, contact_options=contact_options,
                                              noise=noise, uncertainty=uncertainty)
        self.model = self.odometry.model
        self.nudged = [RoverModel(rover, replace(soil, **{k: getattr(soil, k) * (1.0 + FD_REL)}), contact_options)
                       for k in SOIL_PARAMETERS]


class SoilBankOdometry(PlanarKalmanFilter):
    """Slip-corrected odometry over a bank of candidate soils (module doc, steps 1–4).

    rover: the rover (Table 1). soils: candidate name -> :class:`Soil` (the classes a map may
    name). initial_pose: (X, Y, psi) [m, m, rad]. soil_probabilities: the map prior
    ``(x, y) -> {name: probability}`` (names among ``soils``; missing names count 0); default:
    the first soil everywhere. contact_options, noise, uncertainty, fuse_gyro: as
    :class:`SlipCorrectedOdometry` (the soil-error tolerance applies to every candidate).
    prune_below: period weight under which a soil is not evaluated, in [0, 1).
    evidence_length: decay length of the residual evidence [m], > 0 (``inf``: never forgets).
    gyro_evidence, torque_evidence: whether the gyro's / the torques' residuals weigh the soils.
    torque_sigma: the torque sensor's white noise [N m] per wheel and sample; default
    ``noise.wheel_torque_sigma``; ``None`` there too: no torque is fused, whatever the
    measurements carry (as :class:`FilterNoise` reads it). torque_scale_sigma: its
    per-wheel scale-factor error (relative, 1-sigma); default ``noise.wheel_torque_scale_sigma``:
    a constant per wheel, six states of each soil's own bias filter (module step 4).
    map_position_uncertainty: look the map up over the position's uncertainty, not at its mean
    alone (:meth:`map_prior`).
    """

    def __init__(
        self,
        rover: Rover,
        soils: Mapping[str, Soil],
        initial_pose: tuple[float, float, float],
        soil_probabilities: SoilPrior | None = None,
        *,
        contact_options: ContactOptions | None = None,
        noise: FilterNoise | None = None,
        uncertainty: ModelUncertainty | None = None,
        fuse_gyro: bool = True,
        prune_below: float = PRUNE_BELOW,
        evidence_length: float = EVIDENCE_LENGTH,
        gyro_evidence: bool = True,
        torque_evidence: bool = True,
        torque_sigma: float | None = None,
        torque_scale_sigma: float | None = None,
        map_position_uncertainty: bool = True,
    ) -> None:
        if not soils:
            raise ConfigError("soils: the bank needs at least one candidate soil")
        if not 0.0 <= prune_below < 1.0:
            raise ConfigError(f"prune_below = {prune_below!r}: allowed range is [0, 1)")
        if not evidence_length > 0.0:
            raise ConfigError(f"evidence_length = {evidence_length!r}: must be > 0 [m]")
        noise = noise or FilterNoise()
        self.names = tuple(soils)
        self._members = [_Member(rover, soils[k], initial_pose, contact_options, noise, uncertainty) for k in self.names]
        self.soil_probabilities = soil_probabilities or single_soil_prior(self.names[0])
        self.map_position_uncertainty = bool(map_position_uncertainty)
        self.fuses_gyro = bool(fuse_gyro)
        self.prune_below = float(prune_below)
        self.evidence_length = float(evidence_length)
        self.gyro_evidence = bool(gyro_evidence)
        self.torque_evidence = bool(torque_evidence)
        sigma = torque_sigma if torque_sigma is not None else noise.wheel_torque_sigma
        self.torque_sigma = None if sigma is None else float(sigma)
        if self.torque_sigma is not None and not self.torque_sigma > 0.0:
            raise ConfigError(f"torque_sigma = {self.torque_sigma!r}: must be > 0 [N m]")
        scale = noise.wheel_torque_scale_sigma if torque_scale_sigma is None else torque_scale_sigma
        self.torque_scale_sigma = float(scale)
        if not 0.0 <= self.torque_scale_sigma < 1.0:
            raise ConfigError(f"torque_scale_sigma = {self.torque_scale_sigma!r}: allowed range is [0, 1)")
        super().__init__(rover, initial_pose, noise=noise, uncertainty=uncertainty)

    _step_state = (*PlanarKalmanFilter._step_state, "_period", "map_fallbacks", "log_evidence", "_member_bias",
                   "_member_covariance", "weights", "evaluated")

    def _solvers(self):
        return [member.odometry.solver for member in self._members]

    def _biases(self):
        common = list(self._members[0].odometry.biases)  # every member has the same bias states
        self._n_common = len(common)
        if len(self.names) == 1:
            return common
        # The class indicators (module step 3), consider states of the updates.
        return [*common, *(Bias(f"class_{name}", CLASS_FLOOR) for name in self.names)]

    @property
    def consider_states(self) -> tuple[int, ...]:
        start = 3 + self._n_common
        return tuple(range(start, 3 + len(self.biases)))

    @property
    def bias_covariance(self) -> np.ndarray:
        """The covariance of the soil-model bias states (soil error, tilt, gyro bias), (m, m)."""
        return self.covariance[3:3 + self._n_common, 3:3 + self._n_common]

    def reset(self) -> None:
        self._period: dict | None = None  # the current period's weights and soil priors (velocity_prior)
        self.map_fallbacks = 0  # look-ups where the map gave nothing usable (uniform instead)
        super().reset()
        for member in self._members:
            member.odometry.reset()
        self.log_evidence = np.zeros(len(self._members))  # lambda_i, relative (max 0)
        # Each soil's own estimate of the bias states given its class (step 4), and of the six
        # torque sensors' scale errors (constants, learned once like a soil error).
        n = self._n_common
        p0 = np.zeros((n + 6, n + 6))
        p0[:n, :n] = self.bias_covariance
        p0[n:, n:] = self.torque_scale_sigma**2 * np.eye(6)
        self._member_bias = [np.zeros(n + 6) for _ in self._members]
        self._member_covariance = [p0.copy() for _ in self._members]
        self.weights = self._weights(*self.initial_pose[0, :2])
        self.evaluated: tuple[str, ...] = ()
        if self.consider_states:
            c = list(self.consider_states)
            self.covariance[np.ix_(c, c)] = _indicator_covariance(np.array(list(self.weights.values())))

    # -- weights -------------------------------------------------------------------------------

    def map_prior(self, x: float, y: float, position_covariance: np.ndarray | None = None) -> np.ndarray:
        """The map's probabilities ``pi_i`` (n,) at (x, y) in the order of :attr:`names`,
        normalised; with ``position_covariance`` (2, 2) [m^2], their expectation over a Gaussian
        position of that covariance, ``E[pi(p)]``, by the 3 x 3 Gauss–Hermite product rule along
        its principal axes (nodes 0 and ±sqrt(3) sigma, weights 2/3 and 1/6 each). The filter's
        position is uncertain by metres while the patches' boundaries are sharp: a lookup at the
        mean alone would trust the wrong side of a boundary fully, and on a side slope a wrong
        class turns the model's yaw rate by tens of degrees per hour. A map that fails at a
        point (raises a ValueError, KeyError, IndexError, TypeError, AttributeError or one of
        ours) or gives no usable value there (non-finite, negative, no candidate named) counts as
        uniform over the candidates at that point, and the lookup is counted once in
        :attr:`map_fallbacks`."""
        if position_covariance is None:
            points, weights = [(x, y)], [1.0]
        else:
            eigenvalues, axes = np.linalg.eigh(0.5 * (position_covariance + position_covariance.T))
            sigma = axes * np.sqrt(np.clip(eigenvalues, 0.0, None))  # columns: 1-sigma along each axis
            points, weights = [], []
            for a, wa in GAUSS_HERMITE_3:
                for b, wb in GAUSS_HERMITE_3:
                    dx, dy = sigma @ np.array([a, b])
                    points.append((x + dx, y + dy))
                    weights.append(wa * wb)
        uniform = np.full(len(self.names), 1.0 / len(self.names))
        pi, failed = np.zeros(len(self.names)), False
        for (px, py), weight in zip(points, weights):
            try:
                given = self.soil_probabilities(float(px), float(py))
                at = np.array([float(given.get(k, 0.0)) for k in self.names])
            except (RoverSlipLocError, ValueError, KeyError, IndexError, TypeError, AttributeError):
                at = np.full(len(self.names), math.nan)
            total = float(np.sum(at))
            if not (np.all(np.isfinite(at)) and np.all(at >= 0.0) and total > 0.0):
                failed, at, total = True, uniform, 1.0
            pi += weight * at / total
        self.map_fallbacks += int(failed)
        return pi / np.sum(pi)

    def _estimate_prior(self) -> np.ndarray:
        """:meth:`map_prior` at the estimated position, over its uncertainty when
        ``map_position_uncertainty`` is on."""
        cov = self.covariance[:2, :2] if self.map_position_uncertainty else None
        return self.map_prior(self.state[0], self.state[1], cov)

    def _weights(self, x: float, y: float) -> dict[str, float]:
        """Posterior class probabilities at (x, y): ``pi_i exp(lambda_i)``, normalised."""
        return dict(zip(self.names, _normalised(self.map_prior(x, y), self.log_evidence).tolist()))

    # -- the period ----------------------------------------------------------------------------

    def predict(self, index: int, m: Measurement, previous: Measurement, bias: np.ndarray, *,
                torques: bool | None = None) -> SoilPrediction:
        """Soil ``index``'s model of the period: its velocity prior and its prediction of the
        gyro (and, with ``torques`` — default: ``torque_evidence``, a torque noise and a
        measurement that carries them — of the six drive torques), with the Jacobians of module step 4."""
        member = self._members[index]
        odo = member.odometry
        bias = bias[: self._n_common]
        self._sync(odo)
        prior = odo.velocity_prior(m, previous, bias)
        index_of = odo._bias_index
        i_soil = [index_of[f"soil_{k}"] - 3 for k in SOIL_PARAMETERS]
        i_tilt, (to_body,) = odo.tilt_states()
        # The white inputs, as the prior takes them: the relative wheel-rate scale (0 with a
        # rim-speed state, whose error is a state) and the tilt noise (the mean of the period's
        # two samples, each body axis).
        # Scaled as every white variance of the step (PlanarKalmanFilter.preview of a part of a period).
        white = self._noise_scale
        input_variance = white * np.array([odo.period_wheel_rates([m])[1][0], 0.5 * self.noise.tilt_sigma**2, 0.5 * self.noise.tilt_sigma**2])
        tilt_body = prior.bias_jacobian[:, i_tilt] @ to_body.T  # dw / d(body roll, pitch): to_body is a rotation
        w0 = prior.mean - prior.bias_jacobian[:, i_soil] @ bias[i_soil]  # the balance itself
        # Gyro row: z_g = r + b_g; dr/d(rate scale) = r0 (the balance is homogeneous in the rates).
        h_gyro = prior.bias_jacobian[2].copy()
        predicted_gyro = prior.mean[2]
        if "gyro_bias" in index_of:
            h_gyro[index_of["gyro_bias"] - 3] += 1.0
            predicted_gyro += bias[index_of["gyro_bias"] - 3]
        g_gyro = np.array([w0[2], *tilt_body[2]])
        gyro_variance = white * self.noise.gyro_sigma**2 + VELOCITY_FLOOR[2] ** 2
        use = (self.torque_evidence and self.torque_sigma is not None and m.wheel_torques is not None) if torques is None else torques
        if use and m.wheel_torques is None:
            raise ConfigError("torques were asked for, but the measurement carries no wheel_torques")
        if use and self.torque_sigma is None:
            raise ConfigError("torques were asked for, but no torque noise is set (torque_sigma or noise.wheel_torque_sigma)")
        if not use:
            return SoilPrediction(prior, np.array([m.yaw_rate]), np.array([predicted_gyro]), h_gyro[None, :],
                                  g_gyro[None, :], input_variance, np.array([gyro_variance]))
        # The drive torques of the soil's contact solutions at its balance w0, and their
        # sensitivities: to w (3 evaluations), to the soil parameters at fixed w (the nudged
        # models) and to the loads (the tilt moves g_z); in the bias states through the
        # balance's own sensitivities dw/dp = B: dtau/dp = dtau/dp|_w + dtau/dw B.
        rates = odo.model_wheel_rates([m])[0]
        steer = np.asarray(m.steer, dtype=float)
        measured = -0.5 * (np.asarray(previous.specific_force, dtype=float) + np.asarray(m.specific_force, dtype=float))
        tilt_axes = _tilt_axes(measured)
        gravity = measured - tilt_axes @ (to_body @ bias[i_tilt])
        model = member.model
        loads = model.wheel_loads(gravity)
        tau0 = model.wheel_state(*w0, rates, steer, loads).contact.torque
        dtau_dw = np.empty((6, 3))
        for k in range(3):
            dw = np.zeros(3)
            dw[k] = FD_VELOCITY
            dtau_dw[:, k] = (model.wheel_state(*(w0 + dw), rates, steer, loads).contact.torque - tau0) / FD_VELOCITY
        loads_z = model.wheel_loads(gravity + np.array([0.0, 0.0, FD_GRAVITY]))  # W = -m g_z / 6
        dtau_dgz = (model.wheel_state(*w0, rates, steer, loads_z).contact.torque - tau0) / FD_GRAVITY
        h_tau = dtau_dw @ prior.bias_jacobian  # (6, m)
        if "rim_speed" in index_of:  # the torques depend on speed ratios only: at the balance, which
            # scales with the rim speed, d tau / d Vbar = dtau/dw w/Vbar + dtau/dOmega Omega/Vbar = 0
            h_tau[:, index_of["rim_speed"] - 3] = 0.0
        for k, nudged in zip(i_soil, member.nudged):
            h_tau[:, k] += (nudged.wheel_state(*w0, rates, steer, loads).contact.torque - tau0) / FD_REL
        # The loads' part of the tilt: per body axis, then into the tilt states through to_body.
        dtau_dbody = h_tau[:, i_tilt] @ to_body.T - np.outer(dtau_dgz, tilt_axes[2])
        h_tau[:, i_tilt] = dtau_dbody @ to_body
        predicted_tau = tau0 + h_tau[:, i_soil] @ bias[i_soil]  # first order in the soil error, as the mean
        # The torques depend on slip and sideslip only: d tau / d(rate scale) = 0.
        g_tau = np.column_stack([np.zeros(6), dtau_dbody])
        measured_tau = np.asarray(m.wheel_torques, dtype=float)
        # The scale errors multiply the true torque, which the measurement estimates for every
        # soil alike: at each soil's own prediction their variance would favour the soil that
        # predicts the larger torque, whatever the data.
        return SoilPrediction(
            prior,
            np.concatenate([[m.yaw_rate], measured_tau]),
            np.concatenate([[predicted_gyro], predicted_tau]),
            np.vstack([h_gyro[None, :], h_tau]),
            np.vstack([g_gyro[None, :], g_tau]),
            input_variance,
            np.concatenate([[gyro_variance], np.full(6, white * self.torque_sigma**2)]),
            np.vstack([np.zeros((1, 6)), np.diag(measured_tau)]),
            self.torque_scale_sigma,
        )

    def _sync(self, odometry: SlipCorrectedOdometry) -> None:
        """Give a member's filter the bank's pose and common bias states: its velocity prior reads
        the heading (a world-fixed tilt drift's rotation into the body) and the rim-speed state
        from its own state vector."""
        n = 3 + self._n_common
        odometry.state[:n] = self.state[:n]

    def velocity_priors(self, ms, previous, bias):
        """The bank steps a batch of one: its run's :meth:`velocity_prior`."""
        return VelocityPrior.stack([self.velocity_prior(ms.measurements[0], previous.measurements[0], bias[0])])

    def velocity_prior(self, m, previous, bias):
        """The mixed prior of the period (module steps 1–4). With the rim-speed IMM of the base
        filter this is called once per mode of the same period: the weights, the evidence and
        the soils' own bias filters are the period's (computed and updated at the first call
        only), the class indicators' dynamics apply to each mode's covariance, and with several
        soils the second mode reuses the first's soil priors scaled to its rim speed (the balance
        is homogeneous of degree one in the wheel rates: w, its sensitivities and its white
        noise's square root scale with the rate; the modes' other states differ by far less than
        their uncertainty). With one soil every mode is evaluated exactly."""
        key = (m.stamp, previous.stamp)
        first = self._period is None or self._period["key"] != key
        common = bias[: self._n_common]
        if first:
            prior = self._estimate_prior()
            weights = _normalised(prior, self.log_evidence)
            active = [i for i in range(len(weights)) if weights[i] >= self.prune_below]
            if not active:  # every weight below a large threshold: keep the most likely
                active = [int(np.argmax(weights))]
            w = weights[active] / np.sum(weights[active])
        else:
            prior, active, w = self._period["prior"], self._period["active"], self._period["w"]
        self.evaluated = tuple(self.names[i] for i in active)
        wants_evidence = len(active) > 1 and (self.gyro_evidence or self.torque_evidence)
        rim = self._bias_index.get("rim_speed")
        if first or len(active) == 1:
            if not wants_evidence:
                predictions = []
                for i in active:
                    self._sync(self._members[i].odometry)
                    predictions.append(self._members[i].odometry.velocity_prior(m, previous, common))
                priors = predictions
            else:
                predictions = [self.predict(i, m, previous, common) for i in active]
                priors = [p.prior for p in predictions]
        else:
            scale = 1.0 if rim is None or self._period["rim"] == 0.0 else self.state[rim] / self._period["rim"]
            keep = None if rim is None else rim - 3  # the rim column, mean / Vbar, does not scale
            priors = [_scaled(p, scale, keep) for p in self._period["priors"]]
        mixed = priors[0] if len(active) == 1 else _mix(priors, w, self.bias_covariance)
        distance = math.hypot(mixed.mean[0], mixed.mean[1]) * (m.stamp - previous.stamp)
        if self.consider_states:
            # The class indicators over the period: Gauss–Markov in the distance driven, towards
            # the covariance of the period's weights; their Jacobian is each model's offset.
            period_weights = np.zeros(len(self.names))
            period_weights[active] = w
            self._advance_indicators(period_weights, distance)
            offsets = np.zeros((3, len(self.names)))
            for i, p in zip(active, priors):
                offsets[:, i] = p.mean - mixed.mean
            mixed = replace(mixed, bias_jacobian=np.hstack([mixed.bias_jacobian, offsets]))
        if first:
            self._period = {"key": key, "prior": prior, "active": active, "w": w, "priors": priors,
                            "rim": 0.0 if rim is None else float(self.state[rim])}
            if len(self.names) > 1:
                self._advance_members(m.stamp - previous.stamp)
            # Old evidence fades with the distance, news or not: a soil it pruned comes back once
            # the rover has left the place that spoke against it.
            self.log_evidence = math.exp(-abs(distance) / self.evidence_length) * self.log_evidence
            if wants_evidence:
                self._update_evidence(active, w, predictions, common)
            self.weights = dict(zip(self.names, _normalised(prior, self.log_evidence).tolist()))
        return mixed

    def _advance_indicators(self, weights: np.ndarray, distance: float) -> None:
        """``c+ = phi c + n``, ``phi = exp(-distance / L)``, stationary covariance that of the
        one-hot indicator under ``weights`` (plus a floor): applied to the filter's covariance."""
        phi = math.exp(-distance / self.evidence_length)
        c = list(self.consider_states)
        p = self.covariance
        p[c, :] *= phi
        p[:, c] *= phi
        p[np.ix_(c, c)] += (1.0 - phi * phi) * _indicator_covariance(weights)

    def _update_evidence(self, active, w, predictions, bias: np.ndarray) -> None:
        """Step 4 (after the period's decay, in velocity_prior): add each soil's log-likelihood (the
        innovation likelihood of its own bias filter, which it then updates)."""
        torques = len(predictions[0].measured) > 1
        channel = ("both" if self.gyro_evidence else "torque") if torques else "gyro"
        if channel == "gyro" and not self.gyro_evidence:
            return
        log_l = np.empty(len(active))
        for j, (i, prediction) in enumerate(zip(active, predictions)):
            log_l[j] = self._member_update(i, prediction.channel(channel), bias)
        # Pruned soils: the mixture's predictive log-likelihood, so the data moves them not at all.
        peak = float(np.max(log_l))
        mixture = peak + math.log(float(np.sum(w * np.exp(log_l - peak))))
        increment = np.full(len(self._members), mixture)
        increment[active] = log_l
        evidence = self.log_evidence + increment
        if np.all(np.isfinite(evidence)):
            self.log_evidence = evidence - np.max(evidence)

    def _member_update(self, i: int, prediction: SoilPrediction, bias: np.ndarray) -> float:
        """Soil ``i``'s own estimate of the bias states (soil error, tilt, gyro bias) and of the
        torque scale errors ``sigma_i`` given its class: the innovation
        ``e = z - h_i - H_i (b_i - b) - H_s sigma_i`` (first order from the shared estimate ``b``
        the prediction was made at), its log-likelihood ``log N(e; 0, S)``,
        ``S = [H H_s] P_i [H H_s]^T + W``, and the Kalman update of ``(b_i, sigma_i, P_i)``
        (Joseph form). So a constant soil error or torque scale error is learned once per class
        instead of counted against it every period: the log-likelihoods add up to the class's
        marginal likelihood."""
        scale = prediction.scale_jacobian if prediction.scale_jacobian is not None else np.zeros((len(prediction.measured), 6))
        h = np.hstack([prediction.jacobian, scale])
        self._share_rim_speed(i, bias)
        p_i = self._member_covariance[i]
        own = self._member_bias[i]
        e = prediction.measured - prediction.predicted - h @ (own - np.concatenate([bias, np.zeros(6)]))
        white = prediction.white
        s = h @ p_i @ h.T + white
        log_l = gaussian_log_density(e, s)
        gain = np.linalg.solve(s, h @ p_i).T  # P H^T S^-1 (S symmetric)
        i_kh = np.eye(len(p_i)) - gain @ h
        self._member_bias[i] = self._member_bias[i] + gain @ e
        p_new = i_kh @ p_i @ i_kh.T + gain @ white @ gain.T
        self._member_covariance[i] = 0.5 * (p_new + p_new.T)
        return log_l

    def _share_rim_speed(self, i: int, bias: np.ndarray) -> None:
        """The rim-speed state (a value, the encoders' and the set point's, not a soil's bias) is
        the shared filter's in every soil's own filter: its estimate and variance, uncorrelated
        with the soil's own states. (Left to each soil's filter from 0, the offset ``0 - Vbar``
        times ``dh/dVbar`` made every soil predict a yaw rate near 0 and torques far off.)"""
        k = self._bias_index.get("rim_speed")
        if k is None:
            return
        k -= 3
        self._member_bias[i][k] = bias[k]
        p = self._member_covariance[i]
        p[k, :] = p[:, k] = 0.0
        p[k, k] = self.bias_covariance[k, k]

    def _advance_members(self, dt: float) -> None:
        """The soils' own bias filters over ``dt``: the bias states' dynamics (``Bias.transition``,
        and the tilt oscillator's rotation)."""
        common = self.biases[: self._n_common]
        phi_q = [b.transition(dt) for b in common]
        f = np.diag([phi for phi, _ in phi_q] + [1.0] * 6)  # the torque scale errors are constants
        for a, b in enumerate(common):
            if b.frequency > 0.0:  # an oscillator's two states rotate, as in the shared filter
                c, s = math.cos(b.frequency * dt), math.sin(b.frequency * dt)
                f[a:a + 2, a:a + 2] = [[c, s], [-s, c]]
        q = np.diag([v for _, v in phi_q] + [0.0] * 6)
        for i in range(len(self._members)):
            self._member_bias[i] = f @ self._member_bias[i]
            self._member_covariance[i] = f @ self._member_covariance[i] @ f.T + q


def _scaled(prior: VelocityPrior, scale: float, keep: int | None) -> VelocityPrior:
    """``prior`` at ``scale`` times its wheel rate: mean and bias Jacobian times ``scale`` (but
    column ``keep``, the rim speed's ``mean / Vbar``), white covariance times ``scale^2``."""
    jac = prior.bias_jacobian * scale
    if keep is not None:
        jac[:, keep] = prior.bias_jacobian[:, keep]
    return VelocityPrior(prior.mean * scale, prior.noise * scale**2, jac, prior.slip)


def _normalised(pi: np.ndarray, log_evidence: np.ndarray) -> np.ndarray:
    """``pi_i exp(lambda_i)`` normalised (n,); zero where the map says zero."""
    with np.errstate(divide="ignore"):
        logw = np.log(pi) + log_evidence
    logw -= np.max(logw)
    w = np.exp(logw)
    return w / np.sum(w)


def _indicator_covariance(weights: np.ndarray) -> np.ndarray:
    """Covariance of a one-hot class indicator with probabilities ``weights`` (n,),
    ``diag(w) - w w^T`` (singular: the indicators sum to one), plus the floor ``CLASS_FLOOR^2``."""
    return np.diag(weights) - np.outer(weights, weights) + CLASS_FLOOR**2 * np.eye(len(weights))


def _mix(priors: list[VelocityPrior], w: np.ndarray, bias_covariance: np.ndarray) -> VelocityPrior:
    """Moment-matched mixture of velocity priors with weights ``w`` (module step 3), without
    the spread of the means, which the class indicators carry."""
    mean = sum(wi * p.mean for wi, p in zip(w, priors))
    jac = sum(wi * p.bias_jacobian for wi, p in zip(w, priors))
    noise = np.zeros((3, 3))
    for wi, p in zip(w, priors):
        dj = p.bias_jacobian - jac
        noise += wi * (p.noise + dj @ bias_covariance @ dj.T)
    slip = sum(wi * p.slip for wi, p in zip(w, priors))
    return VelocityPrior(mean, 0.5 * (noise + noise.T), jac, slip)

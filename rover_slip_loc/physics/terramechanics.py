"""Compliant wheel on compliant ground: the wheel–soil contact model (paper Eqs. 1–9, METHOD §1).

Angles ``theta`` are measured at the wheel centre from the downward vertical, positive towards
the direction of travel; ``theta0`` is the entry angle, ``theta1`` bounds the flattened part of
the tyre (``[-theta1, theta1]``). Everything is vectorised over wheels: inputs broadcast to a
common shape ``(m,)`` and every output has that shape. SI units throughout.

The integrals are computed with fixed Gauss–Legendre nodes on the rigid arc ``[theta1, theta0]``
and on the flat part ``[-theta1, theta1]``; ``theta0`` comes from a bracketed (safeguarded
Newton) solve of the vertical balance, Eq. 2. The computation itself is compiled with numba, in
:mod:`rover_slip_loc.physics.terramechanics_kernel`: in numpy, the per-call overhead left a vectorised
version only 3–8x faster than the adaptive reference for six wheels, where the issue asks for
100x (benchmarks/RESULTS_contact.md). This module holds the model's constants, its options and
the handling of the input arrays. :mod:`rover_slip_loc.physics.terramechanics_reference` computes the
same quantities with adaptive quadrature, for tests and the benchmark.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rover_slip_loc.physics import terramechanics_kernel as kernel
from rover_slip_loc.physics.config import Soil
from rover_slip_loc.errors import ConfigError

SHEAR_DISPLACEMENTS = ("paper", "janosi")
ENTRY_ANGLE_RTOL = 1e-11  # relative residual of Eq. 2 at the solved theta0
ENTRY_ANGLE_MAX_ITER = 100  # Newton (or bisection) steps per stage of the theta0 solve


@dataclass(frozen=True)
class ContactOptions:
    """Model options a terramechanics user may want to change.

    rigid: a rigid wheel, no tyre flattening (as if ``p_gr`` were infinite).
    shear_displacement: ``"paper"``, the paper's ``j = R s (theta0 - theta)``, or ``"janosi"``,
        the full Janosi–Hanamoto ``j = R[(theta0 - theta) - (1 - s)(sin theta0 - sin theta)]``.
    bulldozing_sideslip_rad: the bulldozing term of Eq. 6 carries ``sgn(alpha)``; it is replaced
        by ``tanh(alpha / bulldozing_sideslip_rad)`` so that it fades in continuously over a
        sideslip of this size instead of jumping at ``alpha = 0`` (which makes the dynamics chatter).
    nodes: Gauss–Legendre nodes on each of the two contact segments.
    """

    rigid: bool = False
    shear_displacement: str = "paper"
    bulldozing_sideslip_rad: float = math.radians(0.5)
    nodes: int = 16

    def __post_init__(self) -> None:
        if self.shear_displacement not in SHEAR_DISPLACEMENTS:
            raise ConfigError(
                f"shear_displacement = {self.shear_displacement!r}: allowed values are {', '.join(SHEAR_DISPLACEMENTS)}"
            )
        if not self.bulldozing_sideslip_rad > 0.0:
            raise ConfigError(f"bulldozing_sideslip_rad = {self.bulldozing_sideslip_rad!r}: must be > 0")
        if not 2 <= self.nodes <= 200:
            raise ConfigError(f"nodes = {self.nodes!r}: allowed range is [2, 200]")


@dataclass(frozen=True)
class ContactSolution:
    """The contact state and wheel-frame loads of each wheel, every field of shape (m,)."""

    theta0: np.ndarray  # entry angle [rad]
    theta1: np.ndarray  # half-angle of the flattened part [rad] (0: the tyre stays round)
    sinkage: np.ndarray  # depth of the wheel's lowest point below the undisturbed surface [m]
    fx: np.ndarray  # longitudinal force (drawbar pull), along the wheel heading [N]
    fy: np.ndarray  # lateral force, to the wheel's left [N]
    mz: np.ndarray  # aligning moment about the vertical [N m]
    # Drive torque about the axle [N m], positive when the motor drives the wheel forwards: the
    # steady-rotation torque that holds the rim shear, R² b ∫ tau_x dθ over the rigid arc and the
    # flat part (in R dθ, as Eq. 3's shear term): see terramechanics_kernel.
    torque: np.ndarray


@functools.lru_cache(maxsize=None)
def _rule(nodes: int) -> np.ndarray:
    """The kernel's table of the ``nodes``-point Gauss–Legendre rule (shared; not to be modified)."""
    return kernel.pack_rule(nodes)


def _wheel_arrays(*values) -> list[np.ndarray]:
    """The values as float64 arrays of one shape (m,), broadcast, C-contiguous and writeable (the
    one array type the kernel is compiled for)."""
    arrays = [np.asarray(value, dtype=np.float64) for value in values]
    shape = arrays[0].shape
    if len(shape) != 1 or any(array.shape != shape for array in arrays[1:]):
        shape = np.broadcast_shapes(*(array.shape for array in arrays)) or (1,)
        size = math.prod(shape)
        arrays = [array.ravel() if array.shape == shape else np.full(size, array.item()) if array.size == 1
                  else np.broadcast_to(array, shape).ravel() for array in arrays]
    return [array if array.flags.c_contiguous and array.flags.writeable else np.array(array) for array in arrays]


class ContactModel:
    """Wheel–soil contact of one wheel type on one soil (Eqs. 1–9)."""

    def __init__(
        self,
        soil: Soil,
        wheel_radius: float,
        wheel_width: float,
        tyre_pressure: float,
        gravity: float,
        options: ContactOptions | None = None,
    ) -> None:
        self.soil = soil
        self.options = options or ContactOptions()
        self.radius = float(wheel_radius)
        self.width = float(wheel_width)
        self.tyre_pressure = math.inf if self.options.rigid else float(tyre_pressure)
        self.gravity = float(gravity)
        self.k = soil.kc / self.width + soil.kphi  # Eq. 1: k = kc/b + kphi
        # Pressure continuity at A: depth of the flattened part, h1 = (p_gr/k)^(1/n).
        self.flat_depth = (self.tyre_pressure / self.k) ** (1.0 / soil.n)
        self.tan_phi = math.tan(soil.phi)
        # Bulldozing coefficients (Eq. 7, Ishigami 2007).
        xc = 0.25 * math.pi - 0.5 * soil.phi
        cot_xc = 1.0 / math.tan(xc)
        self.d1 = cot_xc + math.tan(xc + soil.phi)
        self.d2 = cot_xc + cot_xc**2 * self.tan_phi  # cot^2(Xc) / cot(phi)
        self._parameters = kernel.pack_parameters(
            radius=self.radius, width=self.width, k=self.k, n=soil.n, flat_depth=self.flat_depth,
            tyre_pressure=self.tyre_pressure, cohesion=soil.c, tan_phi=self.tan_phi, kx=soil.kx, ky=soil.ky,
            d1=self.d1, d2=self.d2, rho=soil.rho, gravity=self.gravity,
            bulldozing_sideslip=self.options.bulldozing_sideslip_rad,
            janosi=self.options.shear_displacement == "janosi",
        )
        self._parameter_rows = self._parameters[None, :]  # the kernel's (k, N_PARAMETERS) form, k = 1
        self._rule = _rule(self.options.nodes)
        self._coarse_rule = _rule(kernel.COARSE_NODES)

    def vertical_load(self, theta0, slip) -> np.ndarray:
        """W(theta0, s) = R b ∫[θ1,θ0](σ cos θ + τx sin θ)dθ + 2 b x_A p_gr [N] (Eq. 2), with
        theta1 from ``cos theta1 = cos theta0 + h1/R``; ``theta0`` in [0, pi/2]."""
        theta0, slip = _wheel_arrays(theta0, slip)
        return kernel.vertical_load(theta0, slip, self._parameters, self._rule)

    def solve(self, load, slip, sideslip) -> ContactSolution:
        """Contact solution (Eqs. 1–9) for ``load`` [N], ``slip`` [-] in [-1, 1] and ``sideslip``
        [rad]: theta0 from Eq. 2 to ``ENTRY_ANGLE_RTOL`` of the load (``pi/2`` for a load the soil
        cannot carry, a buried wheel; 0 for a load ``<= 0``), then Fx, Fy, Mz (Eqs. 3, 6, 9) and
        the drive torque T = R² b ∫ tau_x dθ.

        Inputs broadcast to one shape (m,); non-finite or out-of-range values are clipped so
        that the result is always finite (a non-finite load counts as 0, slip is clipped to
        [-1, 1] and sideslip to (-pi/2, pi/2), NaN to 0). One model's wheels: :func:`solve_contacts`.
        """
        load, slip, sideslip = _wheel_arrays(load, slip, sideslip)
        return solve_contacts((self,), np.zeros(load.size, dtype=np.intp), load, slip, sideslip)


def solve_contacts(models: Sequence[ContactModel], which: np.ndarray, load: np.ndarray, slip: np.ndarray,
                   sideslip: np.ndarray) -> ContactSolution:
    """:meth:`ContactModel.solve` of many models' wheels in one kernel call: wheel ``i`` (inputs
    float64 arrays of shape (m,), as :meth:`ContactModel.solve` sanitises them) on
    ``models[which[i]]`` (``which`` (m,) integers). The models must share their quadrature
    (``ContactOptions.nodes``): a ConfigError otherwise."""
    first = models[0]
    if any(model.options.nodes != first.options.nodes for model in models):
        raise ConfigError("solve_contacts: the models' ContactOptions.nodes differ; allowed: one quadrature for all")
    rows = first._parameter_rows if len(models) == 1 else np.stack([model._parameters for model in models])
    out = kernel.solve_wheels(load, slip, sideslip, rows, np.asarray(which, dtype=np.intp), first._rule,
                              first._coarse_rule, ENTRY_ANGLE_RTOL, ENTRY_ANGLE_MAX_ITER)
    return ContactSolution(*out)  # the kernel's rows (OUT_*) are in the order of the fields

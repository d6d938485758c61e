"""Equations of motion and time stepping of the bogie on one rail (paper Sec. 2.1, Eqs. 1-2).

Degrees of freedom (z positive downward, SI units), collected in the position vector q:

    q = [frame_z, frame_pitch (only for n >= 2), wheel_z_1, ..., wheel_z_n]

``frame_pitch`` (rad) is positive when the leading end of the frame moves down. Wheel i sits at
the longitudinal offset s_i from the frame centre (positive ahead). The compression of primary
suspension i is e_i = frame_z + s_i * frame_pitch - wheel_z_i (positive when compressed), the
Hertz compression of contact i is delta_i = wheel_z_i - rail_z_i - r_i (rail_z_i: the rail
surface under wheel i, irregularity included, as the track sends it; r_i the profile drop of a
wheel flat or out-of-round tread, :mod:`railcosim_fmus.vehicle.wheel_defects`, zero for round
wheels). Eq. 1 of the paper then reads

    m_f  frame_z''     = m_f g + F_ext - sum_i S_i
    J_f  frame_pitch'' =              - sum_i s_i S_i
    m_u  wheel_z_i''   = m_u g + S_i - F_i

with S_i = k_s e_i + c_s e_i' and the contact force F_i = C_H max(delta_i, 0)^(3/2) (Eq. 2): the
contact is massless and only transmits compression, so a wheel that lifts off carries no force.
Compression, force and tangent come from :mod:`railcosim_fmus.vehicle.contact`.

Integration inside a step (why this scheme): classical fourth-order Runge-Kutta with fixed,
equal internal substeps. The substep is bounded at model assembly by
h |lambda|_max <= substep_ratio (default 0.1), where |lambda|_max is the largest eigenvalue
modulus of the model linearised at a wheel load of ``stiffness_load_factor`` (default 4) times
the static load: the wheel-on-Hertz-spring modes (about 190 Hz, k_lin = 1.4e9 N/m) and, with
Table 1's small J_b, an overdamped pitch root near -1800 1/s. At h |lambda| = 0.1 RK4 is far
inside its stability region (|h lambda| < 2.8) and its relative error per substep is about
(h lambda)^5 / 120 ~ 1e-7, so any communication step the master chooses is integrated to that
accuracy: a step of length H uses ceil(H / h_max) equal substeps. A fixed number of substeps
for a given H makes the step a smooth, deterministic function of its inputs (no error
controller that switches step sequences between two iterations of the master), which a
strongly coupled master iterating on the rail inputs needs, and gives bit-identical repeats
after a rollback. An implicit scheme would buy nothing here: the fastest mode must be resolved
anyway because its response is physical (wheel-rail force oscillation), and the loss of contact
makes the right-hand side non-smooth, which adaptive implicit solvers handle poorly.

Rail motion within a communication step [t_n, t_n + H] (the master iterates on it): the
rail surface under each wheel follows the cubic Hermite curve through its position and
velocity at the start and at the end of the step (:class:`RailMotion`). This is exact for rail
motion up to cubic in time, fourth-order accurate like RK4 otherwise, C1 across steps, and
linear in the four values, so a quasi-Newton master sees a smooth map. The end values are what
the project master sets before fmi2DoStep (end-of-step values, orchestrator/master.py); the
start values are the end values of the previous step, kept in the state. The end-of-step
outputs are evaluated with the rail at its end position.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..common.errors import RailcosimError
from .contact import ContactLaw, HertzLaw, contact_compression
from .kernels import compiled_rk4
from .parameters import VehicleParameters


class VehicleStepError(RailcosimError, ValueError):
    """A step or an initialisation cannot be completed (bad inputs or failed integration)."""


@dataclass(frozen=True)
class IntegratorSettings:
    """Settings of the internal fixed-substep RK4 integration (see module docstring)."""

    substep_ratio: float = 0.1
    """Bound on h |lambda|_max for the internal substep h (-)."""

    stiffness_load_factor: float = 4.0
    """Wheel load, as a multiple of the static load, at which the Hertz tangent stiffness used
    for the substep bound is taken (-). The stiffness grows as load^(1/3)."""

    max_compression: float = 1e-3
    """Largest plausible Hertz compression (m); about 35 times the static wheel load. A step
    ending above it is reported as failed (inputs inconsistent with the model)."""

    max_substeps: int = 1_000_000
    """Largest number of internal substeps in one communication step (-)."""

    def __post_init__(self) -> None:
        checks = (
            ("substep_ratio", self.substep_ratio, 0.0, 2.0),
            ("stiffness_load_factor", self.stiffness_load_factor, 1.0, math.inf),
            ("max_compression", self.max_compression, 0.0, math.inf),
        )
        for name, value, low, high in checks:
            if not (isinstance(value, (int, float)) and low < value <= high):
                raise ValueError(f"{name} = {value!r}: must be in ({low}, {high}]")
        if not (isinstance(self.max_substeps, int) and self.max_substeps >= 1):
            raise ValueError(f"max_substeps = {self.max_substeps!r}: must be an integer >= 1")


class VehicleModelParameters(Protocol):
    """What the integrator, the static equilibrium and the FMU core need from a parameter set.

    :class:`~railcosim_fmus.vehicle.parameters.VehicleParameters` (the bogie) and
    :class:`~railcosim_fmus.vehicle.car.CarParameters` (a car) provide it; a composed train
    can too.
    """

    @property
    def wheelset_count(self) -> int:
        """Number n of wheels on the modelled rail (-)."""
        ...

    @property
    def contact_law(self) -> ContactLaw:
        """Wheel-rail law of Eq. 2 shared by the n wheels."""
        ...

    def static_wheel_loads(self) -> np.ndarray:
        """Static wheel-rail force of each wheel on a rigid level rail (N), shape (n,)."""
        ...

    def wheel_offsets(self) -> list[float]:
        """Longitudinal position of each wheel relative to the vehicle's reference point (m),
        positive ahead; wheel 1 leads."""
        ...


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class VehicleModel:
    """Assembled matrices of Eq. 1 for one parameter set; build with :func:`build_model`."""

    parameters: VehicleModelParameters
    settings: IntegratorSettings
    mass: np.ndarray
    """Diagonal of the mass matrix M_bb (kg, kg m^2), ordered as q."""
    suspension_map: np.ndarray
    """G with suspension compressions e = G q (one row per suspension x ndof): the bogie's n
    primary suspensions; for a car the secondary suspensions first, then the primary ones."""
    stiffness: np.ndarray
    """Suspension stiffness matrix G^T diag(k) G (N/m, N m/rad ...); k_s G^T G for the bogie."""
    damping: np.ndarray
    """Suspension damping matrix G^T diag(c) G; c_s G^T G for the bogie."""
    constant_force: np.ndarray
    """Gravity and carbody share F_ext as generalised forces (N, N m)."""
    wheel_index: np.ndarray = field(repr=False)
    """Index of wheel_z_i in q."""
    contact_law: ContactLaw = field(repr=False)
    """Wheel-rail law of Eq. 2 (``parameters.contact_law``)."""
    max_substep: float = 0.0
    """Largest internal RK4 substep (s)."""

    @property
    def dof_count(self) -> int:
        return int(self.mass.size)

    @property
    def wheelset_count(self) -> int:
        return self.parameters.wheelset_count


@dataclass(frozen=True)
class VehicleState:
    """Positions q (m, rad) and velocities q' (m/s, rad/s) of the vehicle, ordered as q."""

    positions: np.ndarray
    velocities: np.ndarray


@dataclass(frozen=True)
class VehicleOutputs:
    """Quantities derived from a state and the rail position at the same instant."""

    contact_force: np.ndarray
    """Wheel-rail force per wheel (N), positive in compression, never negative."""
    compression: np.ndarray
    """Hertz compression wheel_z - rail_z per wheel (m); negative when the wheel has lifted."""
    accelerations: np.ndarray
    """q'' (m/s^2, rad/s^2), ordered as q."""


def build_model(
    parameters: VehicleParameters, settings: IntegratorSettings | None = None
) -> VehicleModel:
    """Assemble the matrices of Eq. 1 and the internal substep for ``parameters``."""
    settings = settings or IntegratorSettings()
    p = parameters
    n = p.wheelset_count
    pitch = 1 if p.has_pitch else 0
    ndof = 1 + pitch + n
    wheel_index = np.arange(1 + pitch, ndof)

    mass = np.empty(ndof)
    mass[0] = p.frame_mass
    if pitch:
        mass[1] = p.frame_pitch_inertia
    mass[wheel_index] = p.unsprung_mass

    suspension_map = np.zeros((n, ndof))
    suspension_map[:, 0] = 1.0
    if pitch:
        suspension_map[:, 1] = p.wheel_offsets()
    suspension_map[np.arange(n), wheel_index] = -1.0
    gram = suspension_map.T @ suspension_map

    constant_force = np.zeros(ndof)
    constant_force[0] = p.frame_mass * p.gravity + p.carbody_force
    constant_force[wheel_index] = p.unsprung_mass * p.gravity

    return assemble_model(
        p, settings, mass=mass, suspension_map=suspension_map,
        stiffness=p.primary_stiffness * gram, damping=p.primary_damping * gram,
        constant_force=constant_force, wheel_index=wheel_index,
    )


def assemble_model(
    parameters: VehicleModelParameters,
    settings: IntegratorSettings,
    *,
    mass: np.ndarray,
    suspension_map: np.ndarray,
    stiffness: np.ndarray,
    damping: np.ndarray,
    constant_force: np.ndarray,
    wheel_index: np.ndarray,
) -> VehicleModel:
    """A :class:`VehicleModel` from its matrices, with the internal substep bound of the
    module docstring (the largest static wheel load times ``stiffness_load_factor``)."""
    model = VehicleModel(
        parameters=parameters,
        settings=settings,
        mass=_frozen(mass),
        suspension_map=_frozen(suspension_map),
        stiffness=_frozen(stiffness),
        damping=_frozen(damping),
        constant_force=_frozen(constant_force),
        wheel_index=np.asarray(wheel_index),
        contact_law=parameters.contact_law,
    )
    load = float(np.max(parameters.static_wheel_loads()))
    tangent = float(model.contact_law.stiffness_at_load(settings.stiffness_load_factor * load))
    spectral_radius = float(np.max(np.abs(np.linalg.eigvals(state_matrix(model, tangent)))))
    object.__setattr__(model, "max_substep", settings.substep_ratio / spectral_radius)
    return model


def state_matrix(model: VehicleModel, contact_stiffness: float) -> np.ndarray:
    """First-order matrix A of the model linearised with ``contact_stiffness`` (N/m) per wheel.

    d/dt [q, q'] = A [q, q'] + const; used for the substep bound (and available to users).
    """
    ndof = model.dof_count
    stiffness = np.array(model.stiffness)
    stiffness[model.wheel_index, model.wheel_index] += contact_stiffness
    inverse_mass = 1.0 / model.mass
    a = np.zeros((2 * ndof, 2 * ndof))
    a[:ndof, ndof:] = np.eye(ndof)
    a[ndof:, :ndof] = -inverse_mass[:, None] * stiffness
    a[ndof:, ndof:] = -inverse_mass[:, None] * model.damping
    return a


def _accelerations(
    model: VehicleModel, positions: np.ndarray, velocities: np.ndarray, rail_z: np.ndarray,
    wheel_profile: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    compression = contact_compression(positions[model.wheel_index], rail_z,
                                      wheel_profile=wheel_profile)
    force = model.contact_law.force(compression)
    generalised = model.constant_force - model.stiffness @ positions - model.damping @ velocities
    generalised[model.wheel_index] -= force
    return generalised / model.mass, force, compression


def evaluate(model: VehicleModel, state: VehicleState, rail_z: np.ndarray,
             wheel_profile: np.ndarray | None = None) -> VehicleOutputs:
    """Contact forces, compressions and accelerations for ``state`` with the rail at ``rail_z``
    (and the wheel treads' profile drop ``wheel_profile``, m, if not None)."""
    rail_z = _checked_vector(rail_z, model.wheelset_count, "rail_z")
    accelerations, force, compression = _accelerations(
        model, state.positions, state.velocities, rail_z, wheel_profile
    )
    return VehicleOutputs(contact_force=force, compression=compression, accelerations=accelerations)


def _checked_vector(values: np.ndarray, size: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (size,):
        raise VehicleStepError(f"{name} has shape {array.shape}: expected ({size},)")
    if not np.all(np.isfinite(array)):
        raise VehicleStepError(f"{name} = {array.tolist()}: all values must be finite")
    return array


def substep_count(model: VehicleModel, step_size: float) -> int:
    """Number of equal RK4 substeps used for a communication step of ``step_size`` (s)."""
    return max(1, math.ceil(step_size / model.max_substep - 1e-9))


@dataclass(frozen=True)
class RailMotion:
    """Rail surface under each wheel during one communication step (m, m/s, z downward).

    The position follows the cubic Hermite curve through ``start_z``, ``start_vz`` at the
    start and ``end_z``, ``end_vz`` at the end of the step.
    """

    start_z: np.ndarray
    start_vz: np.ndarray
    end_z: np.ndarray
    end_vz: np.ndarray

    @classmethod
    def uniform(cls, z: np.ndarray, vz: np.ndarray, step_size: float) -> RailMotion:
        """Rail moving at constant velocity ``vz`` from ``z`` over ``step_size`` (s)."""
        z = np.asarray(z, dtype=float)
        vz = np.asarray(vz, dtype=float)
        return cls(z, vz, z + vz * step_size, vz)

    @classmethod
    def at_rest(cls, z: np.ndarray) -> RailMotion:
        """Rail held still at ``z``."""
        z = np.asarray(z, dtype=float)
        return cls(z, np.zeros_like(z), z, np.zeros_like(z))

    def polynomial(self, step_size: float) -> tuple[np.ndarray, ...]:
        """Coefficients c0..c3 of z(s) = c0 + c1 s + c2 s^2 + c3 s^3, s = (t - t_n)/H."""
        z0, z1 = self.start_z, self.end_z
        d0, d1 = self.start_vz * step_size, self.end_vz * step_size
        return z0, d0, 3.0 * (z1 - z0) - 2.0 * d0 - d1, 2.0 * (z0 - z1) + d0 + d1


def _rail_at(coefficients: tuple[np.ndarray, ...], s: float) -> np.ndarray:
    c0, c1, c2, c3 = coefficients
    return c0 + s * (c1 + s * (c2 + s * c3))


def step(
    model: VehicleModel,
    state: VehicleState,
    rail: RailMotion,
    step_size: float,
    wheel_profile: Callable[[float], np.ndarray] | None = None,
    use_compiled: bool = True,
) -> tuple[VehicleState, VehicleOutputs]:
    """Advance ``state`` by ``step_size`` (s) with the rail moving as ``rail``.

    With ``use_compiled`` (the default) and the Hertz law, the step is one call of the
    model's :class:`~railcosim_fmus.vehicle.stepper.StepPlan` (the numba kernel, or its
    pure-Python fallback without numba): the FMU core's step, bit for bit. Otherwise, and
    for whatever the plan cannot complete, :func:`reference_step` (numpy), whose arguments,
    result and errors these are; the two agree to round-off (tests/test_speed_vehicle.py).
    """
    if use_compiled:
        from .stepper import whole_step  # here: the stepper module imports this one

        done = whole_step(model, state, rail, step_size, wheel_profile)
        if done is not None:
            return done
    return reference_step(model, state, rail, step_size, wheel_profile, use_compiled)


def reference_step(
    model: VehicleModel,
    state: VehicleState,
    rail: RailMotion,
    step_size: float,
    wheel_profile: Callable[[float], np.ndarray] | None = None,
    use_compiled: bool = True,
) -> tuple[VehicleState, VehicleOutputs]:
    """Advance ``state`` by ``step_size`` (s) with the rail moving as ``rail``: the numpy
    reference (with ``use_compiled``, round wheels and the Hertz law, its RK4 substeps run
    the numba kernel of ``kernels.compiled_rk4``; the outputs are numpy's).

    Args:
        model: assembled model.
        state: state at the start of the step.
        rail: rail surface positions and velocities under the wheels at both ends of the step.
        step_size: communication step H > 0 (s).
        wheel_profile: profile drop of the wheel treads (m, per wheel) as a function of the
            fraction s in [0, 1] of the step (wheel flats, out-of-round wheels:
            :mod:`railcosim_fmus.vehicle.wheel_defects`), evaluated at every RK4 stage
            time; None for round wheels.

    Returns:
        The state at the end of the step and the outputs there, evaluated with the rail at
        ``rail.end_z``.

    Raises:
        VehicleStepError: non-finite inputs, non-positive step, non-finite result or a
            compression above ``settings.max_compression``. The input state is never modified.
    """
    n = model.wheelset_count
    rail = RailMotion(
        *(
            _checked_vector(getattr(rail, name), n, name)
            for name in ("start_z", "start_vz", "end_z", "end_vz")
        )
    )
    if not (math.isfinite(step_size) and step_size > 0.0):
        raise VehicleStepError(f"step size {step_size!r} s: must be finite and positive")
    substeps = substep_count(model, step_size)
    if substeps > model.settings.max_substeps:
        raise VehicleStepError(
            f"step size {step_size!r} s needs {substeps} internal substeps, more than "
            f"max_substeps = {model.settings.max_substeps}"
        )
    h = step_size / substeps
    coefficients = rail.polynomial(step_size)
    q = np.array(state.positions, dtype=float)
    v = np.array(state.velocities, dtype=float)
    law = model.contact_law
    kernel = compiled_rk4() if (wheel_profile is None and use_compiled
                                and type(law) is HertzLaw) else None
    if kernel is not None and isinstance(law, HertzLaw):
        # the numpy loop of _rk4_substeps, compiled (railcosim_fmus.vehicle.kernels): round
        # wheels, Hertz law
        q, v = kernel(model.mass, model.stiffness, model.damping, model.constant_force,
                      np.ascontiguousarray(model.wheel_index, dtype=np.int64),
                      float(law.hertz_constant),
                      *(np.array(c, dtype=float) for c in coefficients),
                      np.array(rail.end_z, dtype=float), q, v, substeps, float(step_size))
    else:
        q, v = _rk4_substeps(model, q, v, rail, coefficients, substeps, h, wheel_profile)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise VehicleStepError(
            f"integration over {step_size!r} s gave a non-finite state (rail from "
            f"{rail.start_z.tolist()} to {rail.end_z.tolist()})"
        )
    new_state = VehicleState(positions=q, velocities=v)
    outputs = evaluate(model, new_state, rail.end_z,
                       None if wheel_profile is None else wheel_profile(1.0))
    worst = float(np.max(outputs.compression))
    if worst > model.settings.max_compression:
        peak_force = float(np.max(outputs.contact_force))
        raise VehicleStepError(
            f"Hertz compression {worst:.6g} m at the end of the step exceeds max_compression = "
            f"{model.settings.max_compression:.6g} m (force {peak_force:.6g} N): rail inputs "
            f"inconsistent with the vehicle"
        )
    return new_state, outputs


def _rk4_substeps(model: VehicleModel, q: np.ndarray, v: np.ndarray, rail: RailMotion,
                  coefficients: tuple[np.ndarray, ...], substeps: int, h: float,
                  wheel_profile: Callable[[float], np.ndarray] | None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The RK4 substeps of :func:`step` in numpy (the reference of the compiled kernel)."""
    rail_end = rail.start_z
    for k in range(substeps):
        # Stage times from an integer substep counter (no drift), as fractions of the step.
        rail_start = rail_end
        rail_mid = _rail_at(coefficients, (k + 0.5) / substeps)
        rail_end = rail.end_z if k + 1 == substeps else _rail_at(coefficients, (k + 1) / substeps)
        if wheel_profile is None:
            drops: tuple[np.ndarray | None, ...] = (None, None, None)
        else:
            drops = tuple(wheel_profile((k + f) / substeps) for f in (0.0, 0.5, 1.0))
        a1 = _accelerations(model, q, v, rail_start, drops[0])[0]
        q2 = q + 0.5 * h * v
        v2 = v + 0.5 * h * a1
        a2 = _accelerations(model, q2, v2, rail_mid, drops[1])[0]
        q3 = q + 0.5 * h * v2
        v3 = v + 0.5 * h * a2
        a3 = _accelerations(model, q3, v3, rail_mid, drops[1])[0]
        q4 = q + h * v3
        v4 = v + h * a3
        a4 = _accelerations(model, q4, v4, rail_end, drops[2])[0]
        q = q + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return q, v


def static_equilibrium(model: VehicleModel, rail_z: np.ndarray) -> VehicleState:
    """State at rest on a rigid rail held at ``rail_z`` (m) under each wheel.

    Solves K q + H^T F(H q - rail_z) = f_const with Newton's method. For the bogie it starts
    from the exact solution for n <= 2 (statically determinate: each suspension carries its
    share of the frame and carbody weight), so for n <= 2 it converges in one or two
    iterations; for other models (a car) from the solution of the model linearised at the
    static wheel loads, which is exact on a level rail for a statically determinate model.
    """
    p = model.parameters
    law = model.contact_law
    n = p.wheelset_count
    rail_z = _checked_vector(rail_z, n, "rail_z")
    if isinstance(p, VehicleParameters):
        q = _bogie_equilibrium_guess(model, p, rail_z)
        static_compression = p.static_compression
    else:
        q = _linearised_equilibrium_guess(model, rail_z)
        static_compression = float(np.max(law.compression_at_load(p.static_wheel_loads())))
    scale = float(np.max(np.abs(q))) + static_compression
    for _ in range(50):
        compression = contact_compression(q[model.wheel_index], rail_z)
        residual = model.stiffness @ q - model.constant_force
        residual[model.wheel_index] += law.force(compression)
        jacobian = np.array(model.stiffness)
        jacobian[model.wheel_index, model.wheel_index] += law.tangent(compression)
        correction = np.linalg.solve(jacobian, residual)
        q = q - correction
        if float(np.max(np.abs(correction))) <= 1e-14 * scale:
            break
    else:
        raise VehicleStepError(
            f"static equilibrium did not converge for rail_z = {rail_z.tolist()}"
        )
    return VehicleState(positions=q, velocities=np.zeros_like(q))


def _bogie_equilibrium_guess(
    model: VehicleModel, p: VehicleParameters, rail_z: np.ndarray
) -> np.ndarray:
    n = p.wheelset_count
    law = model.contact_law
    wheel_load = np.full(n, p.static_wheel_load)
    suspension_force = wheel_load - p.unsprung_mass * p.gravity
    wheel_z = rail_z + law.compression_at_load(wheel_load)
    frame_at_wheels = wheel_z + suspension_force / p.primary_stiffness
    frame_columns = model.suspension_map[:, : model.dof_count - n]
    frame_dofs, *_ = np.linalg.lstsq(frame_columns, frame_at_wheels, rcond=None)
    return np.concatenate([frame_dofs, wheel_z])


def _linearised_equilibrium_guess(model: VehicleModel, rail_z: np.ndarray) -> np.ndarray:
    # K q + P + k_t (H q - rail_z - delta_0) = f_const with the law's tangent k_t at the static
    # loads P, where the compression is delta_0.
    law = model.contact_law
    loads = np.asarray(model.parameters.static_wheel_loads(), dtype=float)
    tangent = np.asarray(law.stiffness_at_load(loads), dtype=float)
    compression = np.asarray(law.compression_at_load(loads), dtype=float)
    matrix = np.array(model.stiffness)
    matrix[model.wheel_index, model.wheel_index] += tangent
    right = np.array(model.constant_force)
    right[model.wheel_index] += tangent * (rail_z + compression) - loads
    return np.linalg.solve(matrix, right)

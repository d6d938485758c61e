"""Monolithic modal reference: bogie, Hertz contact and modal track-ground model solved as one
initial value problem (paper Eqs. 1-2, 14, 16-26).

The system is the paper's Eq. 22 with the contact force as an algebraic variable (an index-1
DAE; the paper carries its impulse instead):

    dq_n/dt   = lambda_n q_n + sum_i row_n(x_i(t)) F_i              (Eq. 14, a_n = 1)
    dy/dt     = J y + b + E F                                        (Eq. 1, y = [q_v, q_v'])
    0         = F_i - C_H max(delta_i, 0)^1.5                        (Eq. 2)
    delta_i   = wheel_z_i - Re(sum_n weight_n row_n(x_i) q_n) - sum_j G_ij F_j - z_irr(x_i)

with the SAME ``ModalModel`` the track FMU steps (eigenvalues, rail shapes, conjugate-pair
weights, residual flexibility G of the static correction). Because of G, the rail deflection
under a wheel depends on the current contact forces: the algebraic loop is part of the DAE.

Integrator (why this one). Three-stage Radau IIA collocation (order 5, stage order 3,
L-stable, stiffly accurate; Hairer & Wanner, Solving ODEs II, Sec. IV.5), the classical method
for stiff index-1 DAEs: the modal equations span |lambda| up to ~3e4 1/s (the modes below the
2 kHz cut-off plus damping pseudo-modes), the Hertz contact is the stiffest coupling, and the
contact force is algebraic. The structure makes every step cheap and exact to solve:

* the modal stage equations are diagonal in n: (I - h lambda_n A) Q_n = q_n 1 + h A g_n with
  A the Radau matrix; with A = T diag(gamma) T^-1 they are solved in closed form for all modes
  at once, and Q_n is affine in the stage forces;
* the vehicle is linear: its stage equations are one small linear solve, affine in the forces;
* so the whole step reduces to a Newton iteration on the 3 n stage forces (n = 2: six
  unknowns) with the exact Jacobian, F = C_H max(delta0 + D F, 0)^1.5, where D collects the
  dynamic flexibilities of the vehicle and of the track over the step (the track part includes
  the residual flexibility at each stage).

No Jacobian is approximated and no iteration is truncated: the step error is the collocation
error alone. The solution is only piecewise smooth in time: the rail shape functions N(x) have
a slope jump at every rail node (Timoshenko interpolation, phi ~ 14), and the irregularity
spline has a jump in its third derivative at every knot. Steps therefore end exactly where a
wheel passes a rail node or a knot (and at the output times), and are subdivided uniformly to
at most ``max_step``; between breakpoints the solution is smooth and the method keeps its
order (measured: tests/test_reference_monolithic.py and the README). Loss of contact (F = 0)
is allowed (the max in the Hertz law), at a local loss of order.

Two implementations of the same run (issue 15): ``MonolithicSolver.run_numpy`` (the steps
below, numpy) and ``run_compiled`` (``kernels_numba.run``: the whole run, steps and outputs,
compiled with numba, the modal algebra rearranged as that module's docstring says; agrees
with the numpy path to round-off, tests/test_reference_compiled.py). ``run`` takes the
compiled one when numba imports, ``RAILCOSIM_NUMBA`` is not ``0`` and the case is one it
covers (Hertz contact laws, no irregularity or a plain spline profile without rail defects);
else the numpy one.
"""

from __future__ import annotations

import math
import os
import time as wallclock
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, cast, overload

import numpy as np
from railcosim_fmus.common.errors import ParameterError, SolverError
from railcosim_fmus.track_ground.elements import linear_interpolation
from railcosim_fmus.track_ground.modal import ModalModel
from railcosim_fmus.vehicle.contact import HertzLaw, contact_compression, solve_contact_forces

from .case import ReferenceCase, output_times
from .coupling import ModalRail, VehicleMatrices
from .outputs import PROBE_GROUPS, OutputTable, Snapshot, write_results

__all__ = ["MonolithicSettings", "MonolithicSolver", "RADAU_A", "RADAU_C", "load_model",
           "solve_monolithic"]

_S6 = math.sqrt(6.0)
RADAU_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
"""Nodes of the 3-stage Radau IIA method."""
RADAU_A = np.array([
    [(88.0 - 7.0 * _S6) / 360.0, (296.0 - 169.0 * _S6) / 1800.0, (-2.0 + 3.0 * _S6) / 225.0],
    [(296.0 + 169.0 * _S6) / 1800.0, (88.0 + 7.0 * _S6) / 360.0, (-2.0 - 3.0 * _S6) / 225.0],
    [(16.0 - _S6) / 36.0, (16.0 + _S6) / 36.0, 1.0 / 9.0],
])
"""Coefficients of the 3-stage Radau IIA method (its last row are the weights)."""
_GAMMA, _T = np.linalg.eig(RADAU_A)
_TINV = np.linalg.inv(_T)

_KERNEL_SOURCE = Path(__file__).with_name("kernels_numba.py")


KERNELS = ("auto", "compiled", "numpy")
"""Values of MonolithicSettings.kernel (and of $RAILCOSIM_REFERENCE_KERNEL)."""


def compiled_kernels() -> ModuleType | None:
    """The compiled run (``kernels_numba``) through the FMUs' stable on-disk numba cache
    (``railcosim_fmus.common.jit``), or None: no numba, or ``RAILCOSIM_NUMBA=0``."""
    from railcosim_fmus.common.jit import load_kernels

    return load_kernels(_KERNEL_SOURCE, "reference_monolithic")


def _radau_polynomials() -> tuple:
    """Constants of (I - z A)^-1 A = (A + z N1 + z^2 det(A) I) / D(z) and
    (I - z A)^-1 1 = (1 + z s1 + z^2 s2) / D(z), D = 1 - a1 z + c2 z^2 - det(A) z^3."""
    a = RADAU_A
    a1 = float(np.trace(a))
    c2 = float((a1 * a1 - np.trace(a @ a)) / 2.0)
    d3 = float(np.linalg.det(a))
    n1 = a @ a - a1 * a
    ones = np.ones(3)
    s1 = (a - a1 * np.eye(3)) @ ones
    s2 = (a @ a - a1 * a + c2 * np.eye(3)) @ ones
    return (RADAU_C.copy(), a.copy(), a1, c2, d3, np.ascontiguousarray(n1), s1, s2)


_SPLIT: dict[int, tuple[ModalModel, tuple[np.ndarray, ...]]] = {}
"""Real and imaginary parts of the last model's modal data (one entry: the model's id)."""


def _split_model(model: ModalModel) -> tuple[np.ndarray, ...]:
    """(lam_re, lam_im, shapes_re, shapes_im) contiguous, cached for the last model."""
    cached = _SPLIT.get(id(model))
    if cached is not None and cached[0] is model:
        return cached[1]
    lam = np.asarray(model.eigenvalues, dtype=complex)
    shapes = np.asarray(model.rail_shapes, dtype=complex)
    arrays = (np.ascontiguousarray(lam.real), np.ascontiguousarray(lam.imag),
              np.ascontiguousarray(shapes.real), np.ascontiguousarray(shapes.imag))
    _SPLIT.clear()
    _SPLIT[id(model)] = (model, arrays)
    return arrays


def _parts(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    values = np.atleast_2d(np.asarray(values, dtype=complex))
    return np.ascontiguousarray(values.real), np.ascontiguousarray(values.imag)


def _hertz_constants(law: Any, n: int) -> np.ndarray | None:
    """C_H of each wheel if every wheel's law is a HertzLaw (else None: numpy path)."""
    if isinstance(law, HertzLaw):
        return np.full(n, float(law.hertz_constant))
    laws, counts = getattr(law, "laws", None), getattr(law, "wheel_counts", None)
    if laws is None or counts is None or not all(isinstance(x, HertzLaw) for x in laws):
        return None
    return np.concatenate([np.full(c, float(x.hertz_constant))
                           for x, c in zip(laws, counts, strict=True)])


def _spline_of(surface: Any) -> tuple[bool, np.ndarray, np.ndarray] | None:
    """(has_profile, knots, coefficients) of the surface's cubic spline, or None if the
    surface is not a plain spline profile (rail defects: numpy path)."""
    if surface.profile is None:
        return False, np.zeros(2), np.zeros((4, 1))
    spline = getattr(surface.profile, "_spline", None)
    if type(surface.profile).__name__ != "SmoothProfile" or spline is None or \
            np.asarray(spline.c).shape[0] != 4:
        return None
    return True, np.ascontiguousarray(spline.x, dtype=float), \
        np.ascontiguousarray(spline.c, dtype=float)


@dataclass(frozen=True)
class MonolithicSettings:
    """Settings of the monolithic modal solver.

    Attributes:
        max_step: s, largest internal step between breakpoints. 2.5e-5 s: measured error of
            the contact-force and rail-displacement histories below 1e-7 of their peaks,
            of the sleeper acceleration below 4e-6, against max_step / 8 (order 5; see
            docs/reference.md).
        newton_tolerance: N, convergence of the Newton iteration on the stage forces (last
            correction). 1e-6 N, i.e. about 1e-11 of the static wheel load.
        max_newton_iterations: per step; more is an error.
        breakpoints: end steps where a wheel passes a rail node or an irregularity knot (the
            solution is not smooth there). Off only to demonstrate the loss of order.
        kernel: 'auto' (the compiled run where numba imports and the case is one it covers,
            else the numpy path), 'compiled' (an error if it cannot run), 'numpy'; None:
            ``$RAILCOSIM_REFERENCE_KERNEL`` if set, else 'auto'. The compiled kernel's first
            compilation on a machine takes some 20-75 s (then cached on disk); the test suite
            sets 'numpy' except where it checks the compiled run against it.
    """

    max_step: float = 2.5e-5
    newton_tolerance: float = 1e-6
    max_newton_iterations: int = 30
    breakpoints: bool = True
    kernel: str | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.max_step, (int, float)) and math.isfinite(self.max_step)
                and self.max_step > 0):
            raise ParameterError(f"MonolithicSettings.max_step = {self.max_step!r}: must be a "
                             "finite number > 0 (s)")
        if not (isinstance(self.newton_tolerance, (int, float)) and self.newton_tolerance > 0):
            raise ParameterError(f"MonolithicSettings.newton_tolerance = "
                             f"{self.newton_tolerance!r}: must be > 0 (N)")
        if not (isinstance(self.max_newton_iterations, int) and
                self.max_newton_iterations >= 1):
            raise ParameterError(f"MonolithicSettings.max_newton_iterations = "
                             f"{self.max_newton_iterations!r}: must be an integer >= 1")
        if self.kernel is not None and self.kernel not in KERNELS:
            raise ParameterError(f"MonolithicSettings.kernel = {self.kernel!r}: must be one of "
                                 f"{', '.join(KERNELS)} or None")

    def kernel_choice(self) -> str:
        """The kernel asked for: `kernel`, else ``$RAILCOSIM_REFERENCE_KERNEL``, else 'auto'."""
        if self.kernel is not None:
            return self.kernel
        value = os.environ.get("RAILCOSIM_REFERENCE_KERNEL", "").strip() or "auto"
        if value not in KERNELS:
            raise ParameterError(f"RAILCOSIM_REFERENCE_KERNEL = {value!r}: must be one of "
                                 f"{', '.join(KERNELS)}")
        return value


@dataclass
class _State:
    """Modal coordinates q (complex), vehicle y = [q_v, q_v'] and contact forces F at t."""

    time: float
    q: np.ndarray
    y: np.ndarray
    force: np.ndarray


def load_model(case: ReferenceCase) -> ModalModel:
    """The modal model of ``case``, from the same cache the track FMU uses."""
    from railcosim_fmus.track_ground.fmu_core import load_modal_model

    return load_modal_model(case.track, case.modal, case.cache_directory)


class MonolithicSolver:
    """Radau IIA steps of the coupled modal problem of ``case`` (see the module docstring)."""

    def __init__(self, case: ReferenceCase, model: ModalModel,
                 settings: MonolithicSettings | None = None) -> None:
        if case.track.sections.hanging_sleepers:
            raise ParameterError("track_sections: hanging sleepers are not modelled by the "
                                 "monolithic reference (their supports would be left open); "
                                 "the track FMU models them (docs/transitions.md)")
        self.case = case
        self.model = model
        self.settings = settings or MonolithicSettings()
        self.rail = ModalRail(model)
        self.vehicle = VehicleMatrices.of(case.vehicle)
        self.law = case.vehicle.contact_law
        self.jac, self.b, self.e = self.vehicle.first_order()
        d2 = self.jac.shape[0]
        stages = RADAU_C.size
        self._kron_aj = np.kron(RADAU_A, self.jac)
        self._kron_ab = np.kron(RADAU_A @ np.ones(stages), self.b)
        self._kron_ae = np.kron(RADAU_A, self.e)
        self._eye_vehicle = np.eye(stages * d2)
        self._wheel_rows = (np.arange(stages)[:, None] * d2 +
                            self.vehicle.wheel_index[None, :]).ravel()
        self._last_rows = np.arange((stages - 1) * d2, stages * d2)
        self._tinv_ones = (_TINV @ np.ones(stages))[None, :]
        self._tinv_a = _TINV @ RADAU_A
        self._stage_mix = _T[:, :, None] * self._tinv_a[None, :, :]  # [k, p, l]
        self.n = case.wheel_count
        self._times: np.ndarray | None = None
        self.lam = self.rail.eigenvalues
        self.weight = self.rail.weight
        probes = case.probes
        self.probe_rail = self.rail.locate(np.array([
            case.track.sleeper_position(probes.sleeper), probes.rail_x]))
        self.sleeper_index = probes.sleeper - 1
        soil_x = model.probe_x.get("soil_surface")
        self.soil_nodes: np.ndarray | None = None
        if soil_x is not None and soil_x.size >= 2:
            # as the track FMU: linear interpolation between the two surface nodes around x
            self.soil_nodes, self.soil_weights = linear_interpolation(soil_x, probes.soil_x)
        # weighted modal rows of the probes at fixed points (the same every output)
        w = self.weight
        self._probe_rows = self.rail.rows(self.probe_rail) * w
        self._sleeper_shapes = {name: model.probe_shapes[name][self.sleeper_index] * w
                                for name in ("sleeper", "ballast_bottom")}
        self._soil_shapes = ([] if self.soil_nodes is None else
                             [model.probe_shapes["soil_surface"][node] * w
                              for node in self.soil_nodes])

    # ------------------------------------------------------------------ initial state
    def initial_state(self) -> _State:
        """Static equilibrium at start_time: the track deflected under the static wheel loads
        at x_i(t0), every wheel at rest on the deflected rail (as the FMUs initialise)."""
        from railcosim_fmus.vehicle.train import static_state, static_wheel_loads, vehicle_model

        case = self.case
        t0 = case.start_time
        x = case.wheel_positions(t0)
        loc = self.rail.locate(x)
        rows = self.rail.rows(loc)
        force = static_wheel_loads(case.vehicle)
        g = rows.T @ force
        q = -g / self.lam
        deflection = (rows * self.weight) @ q
        rail_z = deflection.real + self.rail.residual(loc, loc) @ force + case.surface.z(x)
        vehicle = static_state(vehicle_model(case.vehicle), rail_z)
        wheel = vehicle.positions[self.vehicle.wheel_index]
        force = self.law.force(contact_compression(wheel, rail_z))
        return _State(t0, q, np.concatenate([vehicle.positions, vehicle.velocities]), force)

    # ------------------------------------------------------------------ one Radau step
    def step(self, state: _State, h: float, guess: np.ndarray
             ) -> tuple[_State, np.ndarray, int, float]:
        """One Radau IIA step of size h from ``state``; ``guess`` (3, n) stage forces.

        Returns (state at t + h, stage forces (3, n), Newton iterations, scaled residual).
        """
        n, s = self.n, 3
        m = self.lam.size
        x = self.case.wheel_positions(state.time + h * RADAU_C)  # (3, n)
        loc = self.rail.locate(x, derivatives=False)
        rows = self.rail.rows(loc).reshape(s, n, m)
        # residual flexibility between the wheels at each stage (diagonal blocks)
        residual = self.rail.residual(loc, loc).reshape(s, n, s, n)
        irregularity = self.case.surface.z(x)

        # modal stage operator (I - h lambda A)^-1 = T diag(1/(1 - h lambda gamma)) T^-1:
        # Q_n = start_map_n q_n + sum_l force_map_n[:, l] g_n,l with g the stage loads
        damp = 1.0 / (1.0 - h * self.lam[:, None] * _GAMMA[None, :])  # (m, 3)
        # (matrix products: with OpenBLAS single-threaded, as the benchmarks and the CI set it,
        # they are several times faster than the equivalent einsum; issue 15)
        start_map = (damp * self._tinv_ones) @ _T.T  # (I - h lambda A)^-1 1, (m, 3)
        weighted = (rows * self.weight).reshape(s * n, m)
        flat_rows = rows.reshape(s * n, m)
        free_rail = (weighted.reshape(s, n, m) * (start_map.T * state.q)[:, None, :]).sum(-1)
        # track_flex[k,i,l,j] = Re sum_n W[k,i,n] force_map_n[k,l] row[l,j,n], with
        # force_map_n[k,l] = sum_p T[k,p] damp_n,p (h T^-1 A)[p,l]: one sum over the modes
        # per p (three small products instead of an (m, 3, 3, n) array)
        per_p = np.stack([(weighted * damp[:, p]) @ flat_rows.T for p in range(s)])
        track_flex = np.einsum("kpl,pkilj->kilj", self._stage_mix * h,
                               per_p.reshape(s, s, n, s, n)).real
        for k in range(s):
            track_flex[k, :, k, :] += residual[k, :, k, :]
        track_flex = track_flex.reshape(s * n, s * n)
        free_rail = free_rail.real

        # vehicle stage equations (linear): (I - h A (x) J) Y = 1 (x) y0 + h (A 1) (x) b
        #                                                       + h (A (x) E) F
        system = self._eye_vehicle - h * self._kron_aj
        rhs = np.empty((system.shape[0], 1 + s * n))
        rhs[:, 0] = np.tile(state.y, s) + h * self._kron_ab
        rhs[:, 1:] = h * self._kron_ae
        solution = np.linalg.solve(system, rhs)
        wheels = solution[self._wheel_rows]
        free = contact_compression(wheels[:, 0], free_rail.ravel(), irregularity.ravel())
        compliance = wheels[:, 1:] - track_flex
        forces, iterations, scaled = solve_contact_forces(
            self.law, free, compliance, guess.ravel(), self.settings.newton_tolerance,
            self.settings.max_newton_iterations)
        stage_forces = forces.reshape(s, n)

        modal_load = np.einsum("kjm,kj->mk", rows, stage_forces)  # g at the stages (m, 3)
        last_map = (damp * _T[-1][None, :]) @ (h * self._tinv_a)
        q = start_map[:, -1] * state.q + (last_map * modal_load).sum(axis=1)
        last = solution[self._last_rows]
        y = last[:, 0] + last[:, 1:] @ forces
        return _State(state.time + h, q, y, stage_forces[-1].copy()), stage_forces, \
            iterations, scaled

    # ------------------------------------------------------------------ outputs
    def snapshot(self, state: _State) -> Snapshot:
        """Every output at the state's time, from the continuous equations (exact time
        derivatives of F, rail and probes; accelerations of probes: modal part, as the FMU)."""
        case, rail, lam, w = self.case, self.rail, self.lam, self.weight
        v = case.speed
        d = self.vehicle.dof_count
        positions, velocities = state.y[:d], state.y[d:]
        force = state.force
        x = case.wheel_positions(state.time)
        loc = rail.locate(x)
        rows, rows_dx = rail.rows(loc), rail.rows(loc, 1)
        flex = rail.residual(loc, loc)
        flex_rate = v * (rail.residual(loc, loc, 1, 0) + rail.residual(loc, loc, 0, 1))
        irregularity = case.surface.z(x)
        irregularity_rate = v * case.surface.slope(x)

        qdot = lam * state.q + rows.T @ force
        modal_deflection = ((rows * w) @ state.q).real
        deflection = modal_deflection + flex @ force
        wheel_z = positions[self.vehicle.wheel_index]
        wheel_vz = velocities[self.vehicle.wheel_index]
        compression = contact_compression(wheel_z, deflection, irregularity)
        stiffness = self.law.tangent(compression)
        # rail velocity without the G dF/dt part, then dF/dt from the Hertz law:
        # (I + K G) dF/dt = K (wheel_vz - rate)
        rate = ((rows * w) @ qdot + v * (rows_dx * w) @ state.q).real + flex_rate @ force + \
            irregularity_rate
        force_rate = np.linalg.solve(np.eye(self.n) + stiffness[:, None] * flex,
                                     stiffness * (wheel_vz - rate))
        rail_vz = rate + flex @ force_rate
        load_rate = rows.T @ force_rate + v * rows_dx.T @ force
        qddot = lam * qdot + load_rate
        accelerations = self.vehicle.accelerations(positions, velocities, force)

        probes: dict[str, tuple[float, float, float]] = {}
        prows = self._probe_rows
        pflex = rail.residual(self.probe_rail, loc)
        pflex_rate = v * rail.residual(self.probe_rail, loc, 0, 1)
        pz = (prows @ state.q).real + pflex @ force
        pv = (prows @ qdot).real + pflex @ force_rate + pflex_rate @ force
        pa = (prows @ qddot).real
        probes["rail_at_sleeper"] = (float(pz[0]), float(pv[0]), float(pa[0]))
        probes["rail"] = (float(pz[1]), float(pv[1]), float(pa[1]))
        for name in ("sleeper", "ballast_bottom"):
            k = self.sleeper_index
            shape = self._sleeper_shapes[name]
            res = rail.probe_residual(name, k, loc)
            res_rate = v * rail.probe_residual(name, k, loc, 1)
            probes[name] = (float((shape @ state.q).real + res @ force),
                            float((shape @ qdot).real + res @ force_rate + res_rate @ force),
                            float((shape @ qddot).real))
        if self.soil_nodes is None:
            probes["soil_surface"] = (0.0, 0.0, 0.0)
        else:
            values = np.zeros(3)
            for node, weight, shape in zip(self.soil_nodes, self.soil_weights,
                                           self._soil_shapes, strict=True):
                res = rail.probe_residual("soil_surface", int(node), loc)
                res_rate = v * rail.probe_residual("soil_surface", int(node), loc, 1)
                values += weight * np.array([
                    (shape @ state.q).real + res @ force,
                    (shape @ qdot).real + res @ force_rate + res_rate @ force,
                    (shape @ qddot).real])
            probes["soil_surface"] = (float(values[0]), float(values[1]), float(values[2]))

        return Snapshot(time=state.time, x=x, force=force.copy(), compression=compression,
                        rail_deflection=deflection, irregularity=irregularity, rail_vz=rail_vz,
                        positions=positions.copy(), velocities=velocities.copy(),
                        accelerations=accelerations, probes=probes)

    # ------------------------------------------------------------------ the run
    def breakpoints(self) -> np.ndarray:
        """Times at which a wheel passes a rail node or an irregularity knot."""
        if not self.settings.breakpoints:
            return np.zeros(0)
        positions = np.concatenate([self.model.rail_x, self.case.surface.knots()])
        return self.case.crossing_times(positions)

    def run(self) -> tuple[list[Snapshot], list, dict[str, float]]:
        """Integrate over the case; returns (snapshots at the output times, per-interval
        StepStats, totals: internal steps, Newton iterations, wall time). The compiled run
        when available (see the module docstring), else :meth:`run_numpy`."""
        kernels = self.kernels()
        if kernels is not None:
            return self.run_compiled(kernels)
        return self.run_numpy()

    def kernels(self) -> ModuleType | None:
        """The compiled kernels this run uses (MonolithicSettings.kernel), or None for the
        numpy path; 'compiled' that cannot run is an error saying why."""
        choice = self.settings.kernel_choice()
        if choice == "numpy":
            return None
        kernels = compiled_kernels()
        covered = self.compiled_inputs() is not None
        if choice == "compiled" and (kernels is None or not covered):
            why = ("numba is not installed, RAILCOSIM_NUMBA=0 or the kernel failed to load"
                   if kernels is None else "the case has a contact law other than Hertz or "
                   "a rail surface with defects")
            raise ParameterError(f"MonolithicSettings.kernel = 'compiled': {why}; use "
                                 "'auto' or 'numpy'")
        return kernels if covered else None

    def compiled_inputs(self) -> dict[str, Any] | None:
        """What the compiled run needs beyond the solver's arrays, or None if it does not
        cover the case (a contact law other than Hertz, a rail surface with defects)."""
        hertz = _hertz_constants(self.law, self.n)
        spline = _spline_of(self.case.surface)
        if hertz is None or spline is None:
            return None
        return {"hertz": hertz, "spline": spline}

    def run_compiled(self, kernels: ModuleType
                     ) -> tuple[list[Snapshot], list, dict[str, float]]:
        """:meth:`run_numpy` with the compiled kernel ``kernels.run`` (same steps, Newton
        iteration and outputs; round-off differences only)."""
        arrays, stats, totals = self.compiled_arrays(kernels)
        return list(SnapshotRows(arrays)), self._step_stats(stats), totals

    def compiled_arrays(self, kernels: ModuleType
                        ) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, float]]:
        """The compiled run's outputs as arrays (one row per output time: time, x, force,
        compression, rail_deflection, irregularity, rail_vz, positions, velocities,
        accelerations (n_out, ...), probes (n_out, 5, 3) in PROBE_GROUPS order), per-interval
        (iterations, worst scaled correction) and the totals."""
        started = wallclock.perf_counter()
        inputs = self.compiled_inputs()
        if inputs is None:
            raise ParameterError("the compiled monolithic run covers Hertz contact laws and "
                                 "plain spline (or no) irregularity only; use run_numpy")
        case, model = self.case, self.model
        times = self._output_times()
        breaks = np.ascontiguousarray(self.breakpoints(), dtype=float)
        state = self.initial_state()
        lam_re, lam_im, sh_re, sh_im = _split_model(model)
        has_profile, knots, coef = inputs["spline"]
        surface = case.surface
        model_data = (lam_re, lam_im, np.ascontiguousarray(self.weight), sh_re, sh_im,
                      np.ascontiguousarray(model.rail_x, dtype=float),
                      np.ascontiguousarray(model.rail_phi, dtype=float),
                      np.ascontiguousarray(model.rail_residual, dtype=float), knots, coef,
                      float(surface.scale), float(surface.offset), has_profile)
        v = self.vehicle
        vehicle = (np.ascontiguousarray(v.mass, dtype=float),
                   np.ascontiguousarray(v.stiffness, dtype=float),
                   np.ascontiguousarray(v.damping, dtype=float),
                   np.ascontiguousarray(v.constant_force, dtype=float),
                   np.ascontiguousarray(v.wheel_index, dtype=np.int64), inputs["hertz"])
        stepping = (np.ascontiguousarray(self.jac), np.ascontiguousarray(self.b),
                    np.ascontiguousarray(self.e))
        names = ("sleeper", "ballast_bottom")
        sleeper_re, sleeper_im = _parts(np.array([self._sleeper_shapes[k] for k in names]))
        sleeper_res = np.array([model.probe_residual[k][self.sleeper_index] for k in names],
                               dtype=float)
        m = self.lam.size
        if self.soil_nodes is None:
            soil_re = soil_im = np.zeros((0, m))
            soil_res = np.zeros((0, model.rail_residual.shape[0]))
            soil_w = np.zeros(0)
        else:
            soil_re, soil_im = _parts(np.array(self._soil_shapes))
            soil_res = np.array([model.probe_residual["soil_surface"][int(k)]
                                 for k in self.soil_nodes], dtype=float)
            soil_w = np.asarray(self.soil_weights, dtype=float)
        probe_re, probe_im = _parts(self._probe_rows)
        geometry = (float(case.first_wheel_position), float(case.speed),
                    float(case.start_time), np.ascontiguousarray(case.wheel_offsets(),
                                                                 dtype=float),
                    np.ascontiguousarray(self.probe_rail.dofs, dtype=np.int64),
                    np.ascontiguousarray(self.probe_rail.n, dtype=float), probe_re, probe_im,
                    sleeper_re, sleeper_im, sleeper_res, soil_re, soil_im, soil_res, soil_w)
        rows, n, d = times.size, self.n, self.vehicle.dof_count
        arrays = {"time": np.empty(rows), "x": np.empty((rows, n)),
                  "force": np.empty((rows, n)), "compression": np.empty((rows, n)),
                  "rail_deflection": np.empty((rows, n)), "irregularity": np.empty((rows, n)),
                  "rail_vz": np.empty((rows, n)), "positions": np.empty((rows, d)),
                  "velocities": np.empty((rows, d)), "accelerations": np.empty((rows, d)),
                  "probes": np.empty((rows, len(PROBE_GROUPS), 3))}
        outputs = tuple(arrays[k] for k in (
            "time", "x", "force", "compression", "rail_deflection", "irregularity", "rail_vz",
            "positions", "velocities", "accelerations", "probes"))
        stats = np.zeros((max(rows - 1, 0), 2))
        q_re = np.ascontiguousarray(state.q.real)
        q_im = np.ascontiguousarray(state.q.imag)
        y = np.array(state.y, dtype=float)
        force = np.array(state.force, dtype=float)
        settings = self.settings
        status, steps, newton, when, correction = kernels.run(
            np.ascontiguousarray(times, dtype=float), breaks, float(settings.max_step),
            float(settings.newton_tolerance), int(settings.max_newton_iterations), q_re, q_im,
            y, force, _radau_polynomials(), model_data, vehicle, stepping, geometry, outputs,
            stats)
        if status == kernels.NO_CONVERGENCE:
            raise SolverError(f"contact Newton iteration did not converge in "
                              f"{settings.max_newton_iterations} iterations (last correction "
                              f"{correction:.3g} N) in the step from t = {when!r} s")
        if status != kernels.OK:
            raise SolverError(f"singular stage equations in the step from t = {when!r} s")
        totals = {"internal_steps": int(steps), "newton_iterations": int(newton),
                  "wall_time": wallclock.perf_counter() - started}
        return arrays, stats, totals

    def _output_times(self) -> np.ndarray:
        """``output_times(case)``, computed once (exact fractions: some ms per run)."""
        if self._times is None:
            self._times = output_times(self.case)
        return self._times

    def _step_stats(self, stats: np.ndarray) -> list:
        """StepStats of each output interval from the compiled run's (iterations, worst)."""
        from railcosim_orchestrator.master import StepStats

        times = self._output_times()
        return [StepStats(k, float(times[k]), float(times[k] - times[k - 1]), int(its),
                          int(its), float(worst), 0, 0)
                for k, (its, worst) in enumerate(stats.tolist(), start=1)]

    def run_numpy(self) -> tuple[list[Snapshot], list, dict[str, float]]:
        """Integrate over the case with :meth:`step` (numpy); returns as :meth:`run`."""
        from railcosim_orchestrator.master import StepStats

        started = wallclock.perf_counter()
        times = output_times(self.case)
        breaks = self.breakpoints()
        state = self.initial_state()
        snapshots = [self.snapshot(state)]
        stats = []
        guess = np.tile(state.force, (3, 1))
        previous: tuple[float, np.ndarray] | None = None
        steps = newton_total = 0
        max_step = self.settings.max_step
        for k in range(1, times.size):
            t_a, t_b = times[k - 1], times[k]
            # breakpoints inside the interval, dropping slivers next to its ends
            sliver = 1e-3 * min(max_step, t_b - t_a)
            inner = breaks[(breaks > t_a + sliver) & (breaks < t_b - sliver)]
            edges = np.concatenate([[t_a], inner, [t_b]])
            iterations = 0
            worst = 0.0
            for e0, e1 in zip(edges[:-1], edges[1:], strict=True):
                count = max(1, math.ceil((e1 - e0) / max_step - 1e-9))
                for j in range(count):
                    # substep ends from an integer counter (no accumulated round-off)
                    end = e1 if j + 1 == count else e0 + (e1 - e0) * (j + 1) / count
                    h = end - state.time
                    if previous is not None:
                        guess = _extrapolate(previous, state.time, h)
                    state, stage_forces, its, scaled = self.step(state, h, guess)
                    state.time = end
                    previous = (h, stage_forces)
                    steps += 1
                    iterations += its
                    worst = max(worst, scaled)
            newton_total += iterations
            snapshots.append(self.snapshot(state))
            stats.append(StepStats(k, float(t_b), float(t_b - t_a), iterations, iterations,
                                   float(worst), 0, 0))
        totals = {"internal_steps": steps, "newton_iterations": newton_total,
                  "wall_time": wallclock.perf_counter() - started}
        return snapshots, stats, totals


def _extrapolate(previous: tuple[float, np.ndarray], t: float, h: float) -> np.ndarray:
    """Stage forces of the next step from the collocation polynomial of the last step
    (quadratic through its three stage values), evaluated at the new stage times."""
    h_prev, forces = previous
    nodes = (RADAU_C - 1.0) * h_prev  # previous stage times relative to t
    targets = RADAU_C * h
    out = np.zeros_like(forces)
    for k, tau in enumerate(targets):
        basis = np.ones(3)
        for a in range(3):
            for b in range(3):
                if a != b:
                    basis[a] *= (tau - nodes[b]) / (nodes[a] - nodes[b])
        out[k] = basis @ forces
    return np.maximum(out, 0.0)


class SnapshotRows(Sequence[Snapshot]):
    """The compiled run's outputs as a sequence of :class:`Snapshot` (made on access: a run
    has thousands, and creating them all costs more than the run)."""

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        self.arrays = arrays

    def __len__(self) -> int:
        return int(self.arrays["time"].size)

    @overload
    def __getitem__(self, index: int) -> Snapshot: ...

    @overload
    def __getitem__(self, index: slice) -> list[Snapshot]: ...

    def __getitem__(self, index: int | slice) -> Snapshot | list[Snapshot]:
        if isinstance(index, slice):
            return [self[k] for k in range(*index.indices(len(self)))]
        k = range(len(self))[index]  # IndexError as a list's
        a = self.arrays
        probes = a["probes"][k].tolist()
        return Snapshot(time=float(a["time"][k]), x=a["x"][k], force=a["force"][k],
                        compression=a["compression"][k],
                        rail_deflection=a["rail_deflection"][k],
                        irregularity=a["irregularity"][k], rail_vz=a["rail_vz"][k],
                        positions=a["positions"][k], velocities=a["velocities"][k],
                        accelerations=a["accelerations"][k],
                        probes={g: tuple(v) for g, v in zip(PROBE_GROUPS, probes, strict=True)})


def _result_of(table: OutputTable, arrays: dict[str, np.ndarray], stats: np.ndarray):
    """The Recorder's Result of the compiled run without files (what ``write_results`` with
    no directory returns: the same values, step statistics as ``MonolithicSolver._step_stats``
    gives them), built from the arrays at once."""
    from dataclasses import MISSING, fields

    from railcosim_orchestrator.master import StepStats
    from railcosim_orchestrator.recording import Result

    times = arrays["time"]
    count = stats.shape[0]
    iterations = stats[:, 0].astype(np.int64)
    known = {"step": np.arange(1, count + 1), "time": times[1:].copy(),
             "step_size": times[1:] - times[:-1], "iterations": iterations,
             "total_iterations": iterations.copy(), "residual": stats[:, 1].copy(),
             "rejections": np.zeros(count, dtype=np.int64),
             "discards": np.zeros(count, dtype=np.int64)}
    steps = {}
    for f in fields(StepStats):
        if f.name in known:
            steps[f.name] = known[f.name]
        else:  # the fields the reference leaves at their defaults
            if f.default is MISSING:
                raise TypeError(f"StepStats.{f.name} has no default")  # pragma: no cover
            steps[f.name] = np.array([f.default] * count)
    return Result(np.array(times), list(table.names), table.values(arrays), steps, None)


def solve_monolithic(case: ReferenceCase, settings: MonolithicSettings | None = None,
                     model: ModalModel | None = None, output_dir=None, write_mat: bool = True):
    """Run the monolithic modal reference for ``case``.

    Args:
        case: the coupled problem and its output grid.
        settings: integrator settings (defaults: :class:`MonolithicSettings`).
        model: the modal model (default: loaded from the cache, reduced on a miss, exactly as
            the track FMU does).
        output_dir: if given, results.csv, steps.csv, results.mat are written there.

    Returns:
        A :class:`railcosim.reference.ReferenceRun`.
    """
    from . import ReferenceRun

    model = model if model is not None else load_model(case)
    solver = MonolithicSolver(case, model, settings)
    table = OutputTable(case)
    kernels = solver.kernels()
    if kernels is not None:
        arrays, raw, totals = solver.compiled_arrays(kernels)
        snapshots: Sequence[Snapshot] = SnapshotRows(arrays)
        if output_dir is None:  # no files: the Result from the arrays at once
            result = _result_of(table, arrays, raw)
        else:
            result = write_results(table, snapshots, solver._step_stats(raw), output_dir,
                                   write_mat)
    else:
        snapshots, stats, totals = solver.run_numpy()
        result = write_results(table, snapshots, stats, output_dir, write_mat)
    # ReferenceRun.snapshots is annotated list; a SnapshotRows is a read-only Sequence of them
    # (all ReferenceRun does with it is iterate, in table.series)
    return ReferenceRun("monolithic", result, cast(list, snapshots), table.skipped, totals,
                        table)

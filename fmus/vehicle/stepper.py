"""One call per communication step of the vehicle FMU core (issue 15, speed).

:func:`railcosim_fmus.vehicle.model.reference_step` is the reference: numpy arrays, a
:class:`~railcosim_fmus.vehicle.model.RailMotion`, the contact law's methods, the outputs
from :func:`~railcosim_fmus.vehicle.model.evaluate`; about 200 numpy calls per step of the
paper case, which cost far more than the arithmetic of a 4-dof model. A :class:`StepPlan`,
built once per model, holds the model as contiguous arrays (for the numba kernels
``kernels_numba.vehicle_step`` and ``vehicle_step_tangent``) and as Python lists of the
non-zero matrix entries (for the pure-Python fallback), and runs a whole step, outputs at
the end included, in one call: the compiled kernel if numba is there (and
``RAILCOSIM_NUMBA`` is not 0), else :func:`python_step`. ``model.step`` and the FMU core
step through it (:func:`whole_step`).

Both do the same operations in the same order: per row the stiffness sum, then the damping
sum, in column order (the fallback skips only the entries that are zero in both matrices,
and a zero entry of one adds an exact zero), the Hertz force where the compression is
positive (loss of contact: no force), then the division by the mass; RK4 stage sums as
written in ``model._rk4_substeps``. So the fallback and the kernel agree to the last bit
on this machine, and both agree with the numpy reference, whose matrix products sum in
BLAS order, to round-off (tests/test_speed_vehicle.py).

Only the Hertz law (one constant per wheel; a train of vehicles with different constants
included) has a plan; any other law (:class:`~railcosim_fmus.vehicle.contact.LinearisedHertzLaw`)
takes the reference. A step the plan cannot complete (non-finite inputs or state, a
compression above ``max_compression``) returns None: the caller then runs the reference,
which raises the error with its message.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence

import numpy as np

from .contact import HertzLaw
from .kernels import compiled_vehicle_kernels
from .model import (
    RailMotion,
    VehicleModel,
    VehicleOutputs,
    VehicleState,
    VehicleStepError,
    substep_count,
)
from .train import TrainContactLaw

__all__ = ["StepPlan", "StepResult", "kernel_arrays", "plan_for", "python_step",
           "stage_fractions", "whole_step"]

StepResult = tuple[np.ndarray, np.ndarray, list[float]]
"""(positions, velocities, values): the state at the end (read-only arrays) and every output
as Python floats, [q, q', contact force, compression, q''] (the kernel's layout)."""

_NO_DROPS = np.zeros((0, 0))
"""The drop table of round wheels (no rows; writable, as the kernels were compiled for)."""


def kernel_arrays(positions: np.ndarray, velocities: np.ndarray, *rail: np.ndarray
                  ) -> list[np.ndarray]:
    """The state (read-only) and rail arrays (writable, contiguous) as the kernels take
    them, copied where they are not."""
    return [_read_only(positions), _read_only(velocities), *(_writable(x) for x in rail)]


def _read_only(array: np.ndarray) -> np.ndarray:
    """``array`` as a read-only float array (the state type the kernels are compiled for)."""
    if array.flags.writeable or array.dtype != np.float64:
        array = np.array(array, dtype=float)
        array.flags.writeable = False
    return array


def _writable(array: np.ndarray) -> np.ndarray:
    """``array`` as a writable contiguous float array (the kernels' rail and drop type)."""
    if not (array.flags.writeable and array.flags.c_contiguous and array.dtype == np.float64):
        array = np.array(array, dtype=float)
    return array


def _hertz_constants(model: VehicleModel) -> list[float] | None:
    """The Hertz constant of each wheel, or None if a wheel's law is not the Hertz law."""
    law = model.contact_law
    n = model.wheelset_count
    if type(law) is HertzLaw:
        return [float(law.hertz_constant)] * n
    if not (isinstance(law, TrainContactLaw)
            and all(type(each) is HertzLaw for each in law.laws)):
        return None
    return [float(each.hertz_constant)  # type: ignore[attr-defined]
            for each, count in zip(law.laws, law.wheel_counts, strict=True)
            for _ in range(count)]


def stage_fractions(substeps: int) -> list[float]:
    """Fractions of the step at the 2 substeps + 1 RK4 stage times, computed as the
    reference does: (k + 0.0) / substeps, (k + 0.5) / substeps, ..., the last 1.0."""
    return [(k + f) / substeps for k in range(substeps) for f in (0.0, 0.5)] + [1.0]


class StepPlan:
    """A model prepared for whole-step calls (see the module docstring)."""

    def __init__(self, model: VehicleModel, hertz: Sequence[float], compiled: bool = True
                 ) -> None:
        self.model = model
        self.ndof = model.dof_count
        self.n = model.wheelset_count
        self.max_compression = float(model.settings.max_compression)
        self._substeps: dict[float, int] = {}
        # arrays for the kernels (writable copies: the type they are compiled for)
        self.mass = np.array(model.mass, dtype=float)
        self.stiffness = np.array(model.stiffness, dtype=float)
        self.damping = np.array(model.damping, dtype=float)
        self.constant_force = np.array(model.constant_force, dtype=float)
        self.wheel_index = np.array(model.wheel_index, dtype=np.int64)
        self.hertz = np.array(hertz, dtype=float)
        # lists for the Python fallback: per row (column, stiffness, damping) where either is
        # not zero (the zero one adds an exact zero: the kernel's sums, bit for bit)
        rows = [tuple((c, float(k), float(d)) for c, (k, d) in enumerate(zip(
            k_row, d_row, strict=True)) if k != 0.0 or d != 0.0)
            for k_row, d_row in zip(self.stiffness, self.damping, strict=True)]
        self.wheels = [(i, int(j), float(c)) for i, (j, c) in
                       enumerate(zip(self.wheel_index, self.hertz, strict=True))]
        wheel_of_dof = {wheel[1]: wheel for wheel in self.wheels}
        self.rows: list[tuple[float, float, tuple[tuple[int, float, float], ...],
                              tuple[int, int, float] | None]] = [
            (float(force), float(mass), row, wheel_of_dof.get(r)) for r, (force, mass, row)
            in enumerate(zip(self.constant_force, self.mass, rows, strict=True))]
        """Per dof: constant force, mass, the row's non-zeros, its wheel (i, dof, C_H) or None."""
        kernels = compiled_vehicle_kernels() if compiled else None
        self._step_kernel: Callable | None = kernels[0] if kernels else None
        self._tangent_kernel: Callable | None = kernels[1] if kernels else None

    @property
    def compiled(self) -> bool:
        """Whether the steps run the numba kernel."""
        return self._step_kernel is not None

    def substeps(self, step_size: float) -> int:
        """RK4 substeps of a step (cached per step size); VehicleStepError as
        ``model.reference_step`` for a bad step size or too many substeps."""
        count = self._substeps.get(step_size)
        if count is None:
            if not (math.isfinite(step_size) and step_size > 0.0):
                raise VehicleStepError(f"step size {step_size!r} s: must be finite and positive")
            count = substep_count(self.model, step_size)
            if count > self.model.settings.max_substeps:
                raise VehicleStepError(
                    f"step size {step_size!r} s needs {count} internal substeps, more than "
                    f"max_substeps = {self.model.settings.max_substeps}")
            if len(self._substeps) < 64:
                self._substeps[step_size] = count
        return count

    def step(self, positions: np.ndarray, velocities: np.ndarray, z0: np.ndarray,
             vz0: np.ndarray, z1: np.ndarray, vz1: np.ndarray, step_size: float,
             substeps: int, drops: np.ndarray | None) -> StepResult | None:
        """The step from (``positions``, ``velocities``) with the rail from (z0, vz0) to
        (z1, vz1) (n values each) and the tread drops at the stage times
        (:func:`stage_fractions`; an array (2 substeps + 1, n), or None for round wheels);
        None if it cannot be completed here (module docstring). The kernels are compiled for
        the FMU core's arrays: a read-only state, writable contiguous float64 rail values
        and drops (:func:`kernel_arrays` makes any arrays so)."""
        ndof, n = self.ndof, self.n
        if self._step_kernel is not None:
            # no conversions here (they would cost as much as the kernel's arithmetic): other
            # array types than the kernels were compiled for compile once more, no error
            result = self._step_kernel(
                self.mass, self.stiffness, self.damping, self.constant_force, self.wheel_index,
                self.hertz, z0, vz0, z1, vz1, _NO_DROPS if drops is None else drops,
                positions, velocities, substeps, step_size)
            values = result.tolist()
            if values[-1] != 0.0:
                return None
            values.pop()
            result.setflags(write=False)  # q and v, views of it, are read-only with it
            q, v = result[:ndof], result[ndof:2 * ndof]
        else:
            rails = (z0.tolist(), vz0.tolist(), z1.tolist(), vz1.tolist())
            if not all(map(math.isfinite, rails[0] + rails[1] + rails[2] + rails[3])):
                return None
            got = python_step(self, positions.tolist(), velocities.tolist(), *rails,
                              step_size, substeps, None if drops is None else drops.tolist())
            if got is None:
                return None
            values = got
            q, v = np.array(values[:ndof]), np.array(values[ndof:2 * ndof])
            q.setflags(write=False)  # (setflags: cheaper than through .flags)
            v.setflags(write=False)
        if max(values[2 * ndof + n:2 * ndof + 2 * n]) > self.max_compression:
            return None
        return q, v, values

    def tangent(self, positions: np.ndarray, velocities: np.ndarray, z0: np.ndarray,
                vz0: np.ndarray, z1: np.ndarray, vz1: np.ndarray, step_size: float,
                substeps: int, drops: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
        """(d F / d z1, d F / d vz1) of :meth:`step` with the same arguments from the
        compiled kernel, or None without numba (the caller then runs
        :func:`railcosim_fmus.vehicle.jacobian.step_jacobian`)."""
        if self._tangent_kernel is None:
            return None
        d_force = self._tangent_kernel(
            self.mass, self.stiffness, self.damping, self.constant_force, self.wheel_index,
            self.hertz, z0, vz0, z1, vz1, _NO_DROPS if drops is None else drops, positions,
            velocities, substeps, step_size)
        return d_force[:, :self.n], d_force[:, self.n:]


def plan_for(model: VehicleModel, compiled: bool = True) -> StepPlan | None:
    """The plan of ``model`` (with the numba kernels if ``compiled`` and they load), or None
    if its contact law is not the Hertz law."""
    hertz = _hertz_constants(model)
    return None if hertz is None else StepPlan(model, hertz, compiled)


def _accelerations(plan: StepPlan, q: list[float], v: list[float], rail: Sequence[float],
                   drop: Sequence[float] | None) -> list[float]:
    """q'' at one stage (the kernel's ``_stage`` in Python, row by row: the same operations)."""
    out = []
    for force, mass, row, wheel in plan.rows:
        acc = 0.0
        dmp = 0.0
        for c, k, d in row:
            acc += k * q[c]
            dmp += d * v[c]
        value = force - acc - dmp
        if wheel is not None:
            i, j, hertz = wheel
            compression = q[j] - rail[i]
            if drop is not None:
                compression = compression - drop[i]
            if compression > 0.0:
                value -= hertz * compression ** 1.5
        out.append(value / mass)
    return out


def python_step(plan: StepPlan, q: list[float], v: list[float], z0: list[float],
                vz0: list[float], z1: list[float], vz1: list[float], step_size: float,
                substeps: int, drops: list[list[float]] | None) -> list[float] | None:
    """The kernel ``vehicle_step`` in pure Python: [q, q', F, delta, q''] at the end of the
    step, or None for a non-finite state."""
    rails = _stage_rails(z0, vz0, z1, vz1, step_size, substeps)
    h = step_size / substeps
    half = 0.5 * h
    sixth = h / 6.0
    stage: Callable[..., list[float]] = _accelerations
    no_drop = drops is None
    for k in range(substeps):
        d0, dm, d1 = (None, None, None) if no_drop else drops[2 * k:2 * k + 3]  # type: ignore[index]
        a1 = stage(plan, q, v, rails[2 * k], d0)
        q2 = [x + half * y for x, y in zip(q, v, strict=True)]
        v2 = [x + half * y for x, y in zip(v, a1, strict=True)]
        a2 = stage(plan, q2, v2, rails[2 * k + 1], dm)
        q3 = [x + half * y for x, y in zip(q, v2, strict=True)]
        v3 = [x + half * y for x, y in zip(v, a2, strict=True)]
        a3 = stage(plan, q3, v3, rails[2 * k + 1], dm)
        q4 = [x + h * y for x, y in zip(q, v3, strict=True)]
        v4 = [x + h * y for x, y in zip(v, a3, strict=True)]
        a4 = stage(plan, q4, v4, rails[2 * k + 2], d1)
        q = [x + sixth * (y + 2.0 * y2 + 2.0 * y3 + y4)
             for x, y, y2, y3, y4 in zip(q, v, v2, v3, v4, strict=True)]
        v = [x + sixth * (y1 + 2.0 * y2 + 2.0 * y3 + y4)
             for x, y1, y2, y3, y4 in zip(v, a1, a2, a3, a4, strict=True)]
    if not all(map(math.isfinite, q + v)):
        return None
    drop = None if no_drop else drops[-1]  # type: ignore[index]
    compression = [q[j] - z1[i] for i, j, _ in plan.wheels]
    if drop is not None:
        compression = [x - d for x, d in zip(compression, drop, strict=True)]
    force = [hertz * x ** 1.5 if x > 0.0 else 0.0
             for x, (_, _, hertz) in zip(compression, plan.wheels, strict=True)]
    return q + v + force + compression + stage(plan, q, v, z1, drop)


def _stage_rails(z0: list[float], vz0: list[float], z1: list[float], vz1: list[float],
                 step_size: float, substeps: int) -> list[tuple[float, ...]]:
    """Rail at the stage times (the kernel's ``_stage_rails``): the cubic Hermite curve of
    ``model.RailMotion.polynomial``, exactly z0 at the start and z1 at the end."""
    times = [((k + 0.5) / substeps, (k + 1) / substeps) for k in range(substeps)]
    wheels = []
    for start, start_v, end, end_v in zip(z0, vz0, z1, vz1, strict=True):
        d0 = start_v * step_size
        d1 = end_v * step_size
        c2 = 3.0 * (end - start) - 2.0 * d0 - d1
        c3 = 2.0 * (start - end) + d0 + d1
        values = [start]
        for middle, last in times:
            values.append(start + middle * (d0 + middle * (c2 + middle * c3)))
            values.append(start + last * (d0 + last * (c2 + last * c3)))
        values[-1] = end  # the end of the step exactly
        wheels.append(values)
    return list(zip(*wheels, strict=True))


_PLANS: dict[int, tuple[weakref.ref, StepPlan | None]] = {}


def _cached_plan(model: VehicleModel) -> StepPlan | None:
    """plan_for(model), kept while the model lives (models are immutable)."""
    key = id(model)
    entry = _PLANS.get(key)
    if entry is not None and entry[0]() is model:
        return entry[1]
    plan = plan_for(model)
    if len(_PLANS) > 256:  # forget models that are gone
        for stale in [k for k, (ref, _) in _PLANS.items() if ref() is None]:
            del _PLANS[stale]
    _PLANS[key] = (weakref.ref(model), plan)
    return plan


def whole_step(model: VehicleModel, state: VehicleState, rail: RailMotion, step_size: float,
               wheel_profile: Callable[[float], np.ndarray] | None
               ) -> tuple[VehicleState, VehicleOutputs] | None:
    """``model.step`` through the model's plan; None if it has no plan or cannot complete
    the step (the caller then runs ``model.reference_step``, which raises the error)."""
    plan = _cached_plan(model)
    if plan is None:
        return None
    n, ndof = plan.n, plan.ndof
    q0, v0, z0, vz0, z1, vz1 = arrays = kernel_arrays(
        state.positions, state.velocities, rail.start_z, rail.start_vz, rail.end_z, rail.end_vz)
    if any(x.shape != (n,) for x in arrays[2:]) or q0.shape != (ndof,) or v0.shape != (ndof,):
        return None
    try:
        substeps = plan.substeps(step_size)
    except VehicleStepError:
        return None
    drops = None if wheel_profile is None else np.array(
        [wheel_profile(fraction) for fraction in stage_fractions(substeps)], dtype=float)
    result = plan.step(q0, v0, z0, vz0, z1, vz1, step_size, substeps, drops)
    if result is None:
        return None
    q, v, values = result
    outputs = np.array(values[2 * ndof:])
    return (VehicleState(np.array(q), np.array(v)),
            VehicleOutputs(outputs[:n], outputs[n:2 * n], outputs[2 * n:]))

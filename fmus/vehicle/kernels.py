"""Optional compiled steps of the vehicle (numba), for the Hertz law.

:func:`compiled_vehicle_kernels` returns the whole-step kernels of
:class:`railcosim_fmus.vehicle.stepper.StepPlan` (``kernels_numba.vehicle_step`` and its
tangent-linear, wheel defects included) or None, then the plan runs its pure-Python fallback.
:func:`compiled_rk4` returns ``kernels_numba.rk4_hertz`` (round wheels) for
:func:`railcosim_fmus.vehicle.model.reference_step`, or None: it then runs its numpy loop,
the reference. None means numba missing or ``RAILCOSIM_NUMBA=0``
(:mod:`railcosim_fmus.common.jit`). The kernels do the same operations per component; the
matrix products sum in their own order, so they agree with numpy to round-off (tested
within 1e-13 relative).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..common.jit import load_kernels

__all__ = ["compiled_rk4"]

_KERNEL: list[Callable | None] = []


def compiled_rk4() -> Callable | None:
    """The numba RK4 kernel (see ``kernels_numba.rk4_hertz``), or None; loaded (or compiled)
    on the first call, for the argument types of
    :func:`railcosim_fmus.vehicle.model.reference_step`
    (read-only model matrices, fresh float arrays)."""
    if not _KERNEL:
        module = load_kernels(Path(__file__).with_name("kernels_numba.py"), "vehicle")
        kernel = None if module is None else module.rk4_hertz
        if kernel is not None:
            try:
                fixed = np.ones(2)
                fixed.flags.writeable = False
                matrix = np.zeros((2, 2))
                matrix.flags.writeable = False
                kernel(fixed, matrix, matrix, fixed, np.arange(1, 2), 1.0, np.zeros(1),
                       np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(2),
                       np.zeros(2), 1, 1e-4)
            except Exception:  # noqa: BLE001 - a numba that cannot compile here: numpy
                kernel = None
        _KERNEL.append(kernel)
    return _KERNEL[0]


_WHOLE_STEP: list[tuple[Callable, Callable] | None] = []


def compiled_vehicle_kernels() -> tuple[Callable, Callable] | None:
    """(``kernels_numba.vehicle_step``, ``kernels_numba.vehicle_step_tangent``): the whole
    step of :class:`railcosim_fmus.vehicle.stepper.StepPlan` and its tangent-linear, or None
    (numba missing, ``RAILCOSIM_NUMBA=0`` or a numba that cannot compile them: the plan then
    runs its Python fallback). Loaded (or compiled) on the first call, for the plan's
    argument types (contiguous writable float arrays, int64 wheel indices, a 2-D drop table,
    a read-only state)."""
    if not _WHOLE_STEP:
        module = load_kernels(Path(__file__).with_name("kernels_numba.py"), "vehicle")
        kernels = None if module is None else (module.vehicle_step,
                                               module.vehicle_step_tangent)
        if kernels is not None:
            try:
                vector, state = np.zeros(1), np.zeros(2)
                state.flags.writeable = False  # the FMU core's states are read-only
                mass, matrix = np.ones(2), np.zeros((2, 2))
                for kernel in kernels:
                    kernel(mass, matrix, matrix, np.zeros(2), np.arange(1, 2, dtype=np.int64),
                           np.ones(1), vector, vector, vector, vector, np.zeros((0, 0)),
                           state, state, 1, 1e-4)
            except Exception:  # noqa: BLE001 - a numba that cannot compile here: Python
                kernels = None
        _WHOLE_STEP.append(kernels)
    return _WHOLE_STEP[0]

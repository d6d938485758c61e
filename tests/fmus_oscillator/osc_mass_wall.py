"""Benchmark FMU 1 of the two-mass oscillator: mass 1 on a spring to the wall.

    wall --k1-- [m1] --kc-- [m2] --k2-- wall        (FMU 1 holds m1 and k1)

Input `coupling.force` (N): force of the coupling spring on mass 1 (positive along +x).
Outputs `coupling.x` (m), `coupling.v` (m/s): position and velocity of mass 1.

The master sets inputs to their values at the END of each step; this FMU ramps the force
linearly from the value it received for the previous step (the value at the start of the
step, kept in its state) to the new one, and integrates exactly (matrix exponential of the
system augmented by the ramp), so the only coupling error is the linear force ramp.

Test hooks (parameters, off by default): `discard_after` / `discard_above` make do_step
return False (fmi2Discard) for steps longer than `discard_above` that end after
`discard_after` and start before `discard_until`.
"""

from __future__ import annotations

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from scipy.linalg import expm


class OscillatorMassWall(Fmi2Slave):
    author = "railcosim tests"
    description = "Two-mass oscillator benchmark, mass 1 with its wall spring"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mass = 1.0
        self.stiffness = 100.0
        self.damping = 0.0
        self.initial_position = 1.0
        self.initial_velocity = 0.0
        self.discard_after = -1.0
        self.discard_until = -1.0
        self.discard_above = 0.0
        self.force = 0.0
        self._state = {"position": 1.0, "velocity": 0.0, "force_at_start": 0.0}
        self._propagators: dict[float, np.ndarray] = {}
        parameters = {
            "mass": "kg", "stiffness": "N/m", "damping": "N.s/m", "initial_position": "m",
            "initial_velocity": "m/s", "discard_after": "s", "discard_until": "s",
            "discard_above": "s",
        }
        # read by railcosim.build.fmubuild, which writes the units into modelDescription.xml
        self.variable_units = {**parameters, "coupling.force": "N", "coupling.x": "m",
                               "coupling.v": "m/s"}
        for name in parameters:
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed,
                                        start=getattr(self, name)))
        self.register_variable(Real("coupling.force", causality=Fmi2Causality.input, start=0.0,
                                    getter=lambda: self.force, setter=self._set_force))
        self.register_variable(Real("coupling.x", causality=Fmi2Causality.output,
                                    getter=lambda: self._state["position"]))
        self.register_variable(Real("coupling.v", causality=Fmi2Causality.output,
                                    getter=lambda: self._state["velocity"]))

    def _set_force(self, value: float) -> None:
        self.force = value

    def enter_initialization_mode(self):
        self._state = {"position": self.initial_position, "velocity": self.initial_velocity,
                       "force_at_start": self.force}

    def exit_initialization_mode(self):
        # parameters and the initial input are final now
        self._state = {"position": self.initial_position, "velocity": self.initial_velocity,
                       "force_at_start": self.force}
        self._propagators = {}

    def _propagator(self, step: float) -> np.ndarray:
        matrix = self._propagators.get(step)
        if matrix is None:
            a = np.zeros((4, 4))  # state [x, v, F, dF/dt], force ramp F(t) linear
            a[0, 1] = 1.0
            a[1, 0] = -self.stiffness / self.mass
            a[1, 1] = -self.damping / self.mass
            a[1, 2] = 1.0 / self.mass
            a[2, 3] = 1.0
            matrix = expm(a * step)
            self._propagators[step] = matrix
        return matrix

    def do_step(self, current_time, step_size):
        end = current_time + step_size
        if (self.discard_after >= 0 and end > self.discard_after
                and current_time < self.discard_until and step_size > self.discard_above):
            return False
        s = self._state
        f0, f1 = s["force_at_start"], self.force
        z = self._propagator(step_size) @ np.array(
            [s["position"], s["velocity"], f0, (f1 - f0) / step_size])
        self._state = {"position": float(z[0]), "velocity": float(z[1]), "force_at_start": f1}
        return True

    # the whole dynamic state, copied both ways (a state may be restored more than once)
    def _get_fmu_state(self):
        return {"state": dict(self._state), "force": self.force}

    def _set_fmu_state(self, state):
        self._state = dict(state["state"])
        self.force = state["force"]

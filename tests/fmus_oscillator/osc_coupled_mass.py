"""Benchmark FMU 2 of the two-mass oscillator: the stiff coupling spring and mass 2.

    wall --k1-- [m1] --kc-- [m2] --k2-- wall        (FMU 2 holds kc, dc, m2 and k2)

Inputs `coupling.x` (m), `coupling.v` (m/s): position and velocity of mass 1.
Output `coupling.force` (N): force of the coupling on mass 1,
kc (x2 - x1) + dc (v2 - v1), evaluated with the inputs at the end of the step (direct
feedthrough). Output `position` (m): position of mass 2 (not an interface variable).

The master sets inputs to their values at the END of each step; this FMU follows mass 1 over
the step with the cubic Hermite curve through the position and velocity it received for the
previous step (start of the step, kept in its state) and the new ones, and integrates
exactly (matrix exponential of the system augmented by the cubic). A stiff spring driven by
a displacement amplifies interpolation errors by kc, hence the cubic.

Test hook: in steps starting at or after `noise_after` (s, off if < 0) the force output gets a
perturbation of up to `noise_amplitude` (N) that changes at every do_step call, so the
interface never converges.
"""

from __future__ import annotations

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from scipy.linalg import expm


class OscillatorCoupledMass(Fmi2Slave):
    author = "railcosim tests"
    description = "Two-mass oscillator benchmark, coupling spring-damper, mass 2, wall spring"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mass = 2.0
        self.stiffness = 300.0
        self.coupling_stiffness = 1.0e6
        self.coupling_damping = 0.0
        self.initial_position = 1.0
        self.initial_velocity = 0.0
        self.noise_after = -1.0
        self.noise_amplitude = 1.0
        self.other_position = 0.0
        self.other_velocity = 0.0
        self._state = self._initial_state()
        self._calls = 0  # deliberately outside the state: the noise differs per evaluation
        self._propagators: dict[float, np.ndarray] = {}
        parameters = {
            "mass": "kg", "stiffness": "N/m", "coupling_stiffness": "N/m",
            "coupling_damping": "N.s/m", "initial_position": "m", "initial_velocity": "m/s",
            "noise_after": "s", "noise_amplitude": "N",
        }
        # read by railcosim.build.fmubuild, which writes the units into modelDescription.xml
        self.variable_units = {**parameters, "coupling.x": "m", "coupling.v": "m/s",
                               "coupling.force": "N", "position": "m"}
        for name in parameters:
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed,
                                        start=getattr(self, name)))
        self.register_variable(Real("coupling.x", causality=Fmi2Causality.input, start=0.0,
                                    getter=lambda: self.other_position,
                                    setter=self._set_other_position))
        self.register_variable(Real("coupling.v", causality=Fmi2Causality.input, start=0.0,
                                    getter=lambda: self.other_velocity,
                                    setter=self._set_other_velocity))
        self.register_variable(Real("coupling.force", causality=Fmi2Causality.output,
                                    getter=self._force))
        self.register_variable(Real("position", causality=Fmi2Causality.output,
                                    getter=lambda: self._state["position"]))

    def _set_other_position(self, value: float) -> None:
        self.other_position = value

    def _set_other_velocity(self, value: float) -> None:
        self.other_velocity = value

    def _force(self) -> float:
        s = self._state
        force = (self.coupling_stiffness * (s["position"] - self.other_position)
                 + self.coupling_damping * (s["velocity"] - self.other_velocity))
        if s["noisy"]:
            force += self.noise_amplitude * ((np.sin(12.9898 * self._calls) * 43758.5453) % 1.0)
        return float(force)

    def _initial_state(self) -> dict:
        return {"position": self.initial_position, "velocity": self.initial_velocity,
                "other_x0": self.other_position, "other_v0": self.other_velocity, "time": 0.0,
                "noisy": False}

    def setup_experiment(self, start_time, *args):
        self._start_time = start_time

    def enter_initialization_mode(self):
        self._state = self._initial_state()

    def exit_initialization_mode(self):
        self._state = self._initial_state()
        self._state["time"] = getattr(self, "_start_time", 0.0)
        self._propagators = {}

    def _propagator(self, step: float) -> np.ndarray:
        matrix = self._propagators.get(step)
        if matrix is None:
            m, kc, dc = self.mass, self.coupling_stiffness, self.coupling_damping
            a = np.zeros((6, 6))  # state [x2, v2, u, u', u'', u'''], u = position of mass 1
            a[0, 1] = 1.0
            a[1, 0] = -(self.stiffness + kc) / m
            a[1, 1] = -dc / m
            a[1, 2] = kc / m
            a[1, 3] = dc / m
            a[2, 3] = a[3, 4] = a[4, 5] = 1.0
            matrix = expm(a * step)
            self._propagators[step] = matrix
        return matrix

    def do_step(self, current_time, step_size):
        self._calls += 1
        s, h = self._state, step_size
        x0, v0, x1, v1 = s["other_x0"], s["other_v0"], self.other_position, self.other_velocity
        # cubic Hermite u(tau) = x0 + v0 tau + c2 tau^2 + c3 tau^3 on [0, h]
        c2 = (3.0 * (x1 - x0) / h - 2.0 * v0 - v1) / h
        c3 = (2.0 * (x0 - x1) / h + v0 + v1) / h**2
        z = self._propagator(h) @ np.array([s["position"], s["velocity"], x0, v0, 2.0 * c2,
                                            6.0 * c3])
        noisy = self.noise_after >= 0 and current_time >= self.noise_after - 1e-9
        self._state = {"position": float(z[0]), "velocity": float(z[1]), "other_x0": x1,
                       "other_v0": v1, "time": current_time + h, "noisy": noisy}
        return True

    def _get_fmu_state(self):
        return {"state": dict(self._state), "other": (self.other_position, self.other_velocity)}

    def _set_fmu_state(self, state):
        self._state = dict(state["state"])
        self.other_position, self.other_velocity = state["other"]

"""How the master feeds inputs over a step (issue 12), tested with recording fake slaves.

The fakes (tests/fmus_oscillator/fakes.py) use the input value they were given, constant over
the step (s <- s + h (gain u + drift)): exactly a standard FMU that holds its inputs. Declared
as such (no input convention) they get the step mean; the order of accuracy of the coupled
pair is measured against the closed-form solution of the same equations.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmus_oscillator.fakes import fake_pair
from railcosim_orchestrator.case import parse_case
from railcosim_orchestrator.connections import Connection
from railcosim_orchestrator.errors import CaseError, CouplingError
from railcosim_orchestrator.master import Master
from railcosim_orchestrator.settings import CouplingSettings, StepControl, ToleranceRule
from railcosim_orchestrator.slave import Capabilities, input_mode_for
from scipy.linalg import expm

LOOP = [Connection("b", "u", "a", "u"), Connection("a", "y", "b", "y")]
HOLDS = Capabilities(can_get_and_set_state=True, can_handle_variable_step=True)
PLAIN = CouplingSettings(acceleration="constant", initial_relaxation=1.0, max_iterations=60)


def test_input_mode_follows_override_then_declaration_then_the_fmi_flags():
    declared = Capabilities(True, True, input_convention="end-of-step")
    interpolates = Capabilities(True, True, can_interpolate_inputs=True)
    assert input_mode_for(HOLDS) == "step-mean"  # a standard FMU that holds its inputs
    assert input_mode_for(interpolates) == "derivatives"  # canInterpolateInputs = true
    assert input_mode_for(declared) == "end-of-step"  # the railcosim convention, declared
    assert input_mode_for(declared, input_derivatives=True) == "derivatives"
    assert input_mode_for(HOLDS, override="end-of-step", input_derivatives=True) == (
        "end-of-step")

    a, b = fake_pair([], capabilities=HOLDS)
    master = Master([a, b], LOOP, StepControl(0.1), PLAIN, 0.0, 1.0,
                    input_modes={"b": "end-of-step"})
    assert master.input_modes == {"a": "step-mean", "b": "end-of-step"}
    with pytest.raises(CouplingError) as caught:
        Master(list(fake_pair([], capabilities=HOLDS)), LOOP, StepControl(0.1), PLAIN, 0.0,
               1.0, input_modes={"a": "derivatives", "b": "mean", "c": "step-mean"})
    text = str(caught.value)
    assert "FMU 'a' cannot interpolate inputs (canInterpolateInputs=false) but its inputs = " \
           "'derivatives'" in text
    assert "FMU 'b' inputs = 'mean': must be one of end-of-step, step-mean, derivatives" in text
    assert "input mode for 'c': there is no FMU of that name" in text


def test_case_file_override(tmp_path):
    (tmp_path / "a.fmu").write_text("")
    case = {"simulation": {"stop_time": 1.0}, "step": {"max_step": 0.1},
            "fmu": [{"name": "a", "path": "a.fmu", "inputs": "step-mean"},
                    {"name": "b", "path": "a.fmu"}]}
    assert parse_case(case, tmp_path).input_modes == {"a": "step-mean"}
    case["fmu"][1]["inputs"] = "hold"
    with pytest.raises(CaseError, match=r"\[\[fmu\]\] #2.inputs = 'hold': must be one of "
                                        "end-of-step, step-mean, derivatives"):
        parse_case(case, tmp_path)


def test_held_inputs_get_the_step_mean_and_the_end_value_after_the_step():
    log: list = []
    a, b = fake_pair(log, capabilities=HOLDS)
    master = Master([a, b], LOOP, StepControl(0.1), PLAIN, 0.0, 1.0)
    master.advance()
    start = dict(zip(master.interface_names, master.values, strict=True))
    log.clear()
    stats = master.advance()
    end = dict(zip(master.interface_names, master.values, strict=True))
    # each pass: the mean is set, the step done, the end value set again, the outputs read
    one_pass = [("a", "set_real"), ("a", "do_step"), ("a", "set_real"), ("a", "get_real"),
                ("b", "set_real"), ("b", "do_step"), ("b", "set_real"), ("b", "get_real")]
    passes = [(s, c) for s, c, _ in log if c in ("set_real", "do_step", "get_real")]
    assert passes == one_pass * stats.iterations
    a_sets = [d["u"] for s, c, d in log if s == "a" and c == "set_real"]
    b_sets = [d["y"] for s, c, d in log if s == "b" and c == "set_real"]
    b_fresh = [d["y"] for s, c, d in log if s == "a" and c == "get_real"]
    u_iterates = a_sets[1::2]  # the values at t + h the iteration proposed to a
    # held value = (value at t + value at t + h) / 2, to the last bit
    assert a_sets[0::2] == [0.5 * (start["b.u"] + u) for u in u_iterates]
    assert b_sets[0::2] == [0.5 * (start["a.y"] + y) for y in b_fresh]
    assert b_sets[1::2] == b_fresh  # b, stepped after a, gets a's fresh output
    assert u_iterates[-1] == pytest.approx(end["b.u"], rel=1e-5)  # the converged iterate


def _fake_pair_exact(t: float) -> float:
    """y(t) of the fake pair's equations, from rest: s_a' = u, s_b' = 1 - y with
    y = s_a + u / 2 and u = s_b - 0.8 y, i.e. u = (s_b - 0.8 s_a) / 1.4 (matrix exponential
    of the affine system augmented by the constant)."""
    u_of = np.array([-0.8, 1.0]) / 1.4  # u = u_of . (s_a, s_b)
    y_of = np.array([1.0, 0.0]) + 0.5 * u_of
    system = np.zeros((3, 3))
    system[0, :2] = u_of
    system[1, :2] = -y_of
    system[1, 2] = 1.0
    s = (expm(system * t) @ np.array([0.0, 0.0, 1.0]))[:2]
    return float(y_of @ s)


def _fake_pair_error(mode: str, step: float) -> float:
    a, b = fake_pair([], capabilities=HOLDS)
    tight = CouplingSettings(tolerances=(ToleranceRule(atol=1e-14, rtol=1e-13),),
                             max_iterations=60)
    master = Master([a, b], LOOP, StepControl(step), tight, 0.0, 1.0,
                    input_modes={"a": mode, "b": mode})
    while master.time < 1:
        master.advance()
    y = master.values[master.interface_names.index("a.y")]
    return abs(y - _fake_pair_exact(1.0))


@pytest.mark.parametrize(("mode", "order"), [("step-mean", 2.0), ("end-of-step", 1.0)])
def test_order_of_accuracy_with_held_inputs(mode: str, order: float):
    # A slave that holds u over the step integrates s' = u with the value it is given: the
    # step mean (u_n + u_n+1) / 2 makes that the trapezoidal rule (local error O(h^3), second
    # order); the end value u_n+1 makes it implicit Euler (a lag of h / 2, first order).
    steps = np.array([0.1, 0.05, 0.025, 0.0125])
    errors = np.array([_fake_pair_error(mode, h) for h in steps])
    slopes = np.diff(np.log(errors)) / np.diff(np.log(steps))
    # a linear system and the iteration converged to 1e-13: the slopes are the scheme's
    # order plus the next term of the error expansion, which fades as h halves (measured
    # 2.0003 to 2.0000 for the mean, 1.09 to 1.03 for the end value); 0.05 at the finest pair
    assert slopes[-1] == pytest.approx(order, abs=0.05)
    assert np.all(np.abs(slopes - order) < 0.1)
    if mode == "step-mean":
        assert errors[0] < 1e-3 * _fake_pair_exact(1.0)  # measured 5e-4 of y at h = 0.1

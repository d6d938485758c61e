"""Local error estimate of the coupled interface and the step-size proposal from it.

Pure numpy, no FMI. The master feeds every FMU the course of its inputs over a communication
step [t_n, t_n+1] as the line between the accepted value at t_n and the value at t_n+1 (the
FMU interpolates, or is given the step mean or the slope; `settings.INPUT_MODES`). The local
error of that representation is the deviation of the true interface signal u(t) from the
chord, largest at mid-step: u'' h^2 / 8 to leading order. The estimate takes u'' from the last
three accepted values (the second divided difference): it is the predictor-corrector
difference of a linear predictor from the two previous values, |u_n+1 - P1(t_n+1)|, times
h_n / (4 (h_n + h_n-1)) (1/8 for equal steps), so it needs no extra pass over the FMUs.

Explicit coupling steps with the predicted inputs and never corrects them: its error in the
inputs at t_n+1 is the interface defect |G(x) - x| of that one pass (x the prediction, G(x)
the outputs the pass gave), which the estimate of an explicit step adds.

Both are scaled per variable by  error_atol + error_tolerance * M, M the largest magnitude the
variable has had in the run and error_atol the absolute part its tolerance rule gives (default
the rule's atol), so that a scaled estimate of 1 is a local error of `error_tolerance` of the
signal's range. Only the tear variables count: the inputs the master predicts and iterates (the
other inputs are fresh outputs of an FMU stepped earlier in the same pass). The estimate is
O(h^2), hence the proposal h_new = safety * h / sqrt(estimate).

Limits: a signal that starts from zero has no relative accuracy there (u = c t^2 gives a scaled
estimate 1 / (16 error_tolerance) at every step size): give its unit an error_atol. The estimate
sees the sampled signal only: a mode of an FMU that the step does not resolve and that is at
rest stays invisible until the scheme excites it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

GROWTH_THRESHOLD = 1.5
"""An accepted step grows only if the proposal is at least this factor above it: fewer,
larger changes keep the secant pairs IQN-ILS reuses (dropped on every change of the step)."""


def chord_deviation(times: Sequence[float], values: Sequence[np.ndarray]) -> np.ndarray:
    """Largest deviation on [times[1], times[2]] of the parabola through the three points from
    the chord through its ends, per variable (the unit of the values).

    The parabola is y1 + f[t1, t2] (t - t1) + f[t0, t1, t2] (t - t1)(t - t2): the deviation is
    |f[t0, t1, t2]| h^2 / 4, h = t2 - t1, i.e. |u''| h^2 / 8 with u'' = 2 f[t0, t1, t2].
    """
    t0, t1, t2 = times
    t0, t1, t2 = float(t0), float(t1), float(t2)
    y0, y1, y2 = values
    y0, y1, y2 = (np.asarray(y0, dtype=float), np.asarray(y1, dtype=float),
                  np.asarray(y2, dtype=float))
    second = ((y2 - y1) / (t2 - t1) - (y1 - y0) / (t1 - t0)) / (t2 - t0)
    return np.abs(second) * (t2 - t1) ** 2 / 4.0


def scaled(error: np.ndarray, atol: np.ndarray, magnitude: np.ndarray,
           error_tolerance: float) -> tuple[float, int]:
    """(max_i error_i / (atol_i + error_tolerance * magnitude_i), its index i); (0, -1) if
    there are no variables."""
    if not len(error):
        return 0.0, -1
    ratio = np.abs(error) / (atol + error_tolerance * magnitude)
    k = int(np.argmax(ratio))
    return float(ratio[k]), k


def proposed_ratio(estimate: float, safety_factor: float, min_ratio: float,
                   max_ratio: float) -> float:
    """Factor for the next step from a scaled O(h^2) estimate, within [min_ratio, max_ratio]."""
    if np.isnan(estimate) or estimate <= 0.0:  # no estimate yet (first step), or exact
        return max_ratio
    if np.isinf(estimate):
        return min_ratio
    return float(min(max_ratio, max(min_ratio, safety_factor / np.sqrt(estimate))))


def error_report(steps: np.ndarray, times: np.ndarray, errors: np.ndarray, atol: np.ndarray,
                 magnitude: np.ndarray, error_tolerance: float, names: Sequence[str],
                 coupling: str, control: str) -> dict[str, Any]:
    """Statistics of the local error estimates of a run (the `coupling_error` of its summary).

    ``errors`` (steps x variables, the variables' units) are the unscaled estimates of the
    accepted steps ``steps`` ending at ``times``; they are scaled here with the largest
    magnitude of each variable over the whole run (``magnitude``), the signal's range, so
    that a variable starting from rest is not judged against its first, tiny values (the
    step control has to use the magnitude so far: its per-step `error_estimate` is larger
    or equal). ``max`` is the largest scaled estimate (1 = the tolerance) with the step, its
    end time and the variable; ``steps_over_tolerance`` counts steps above 1.
    """
    report: dict[str, Any] = {
        "coupling": coupling, "control": control, "error_tolerance": error_tolerance,
        "estimate": "interface defect and chord deviation" if coupling == "explicit"
        else "chord deviation",
        "steps_estimated": int(len(steps)),
    }
    if not len(steps) or not errors.shape[1]:
        report.update(max=None, mean=None, step_of_max=None, time_of_max_s=None,
                      variable_of_max=None, steps_over_tolerance=0, exceeds_tolerance=False)
        return report
    with np.errstate(invalid="ignore"):
        ratio = np.abs(errors) / (atol + error_tolerance * magnitude)
    per_step = np.nanmax(np.where(np.isfinite(ratio), ratio, np.inf), axis=1)
    k = int(np.argmax(per_step))
    over = int(np.count_nonzero(per_step > 1.0))
    report.update(
        max=float(per_step[k]), mean=float(np.mean(per_step)), step_of_max=int(steps[k]),
        time_of_max_s=float(times[k]), variable_of_max=names[int(np.argmax(np.where(
            np.isfinite(ratio[k]), ratio[k], np.inf)))],
        steps_over_tolerance=over, exceeds_tolerance=over > 0)
    return report


def error_warning(report: Mapping[str, Any]) -> str | None:
    """One line for the console if the run's estimate exceeded its tolerance, else None."""
    if not report.get("exceeds_tolerance"):
        return None
    advice = ("use coupling = 'iterative'" if report["coupling"] == "explicit" else
              "use a smaller [step] max_step or [step] control = 'error'")
    return (f"coupling error estimate {report['max']:.3g} times the tolerance (error_tolerance "
            f"= {report['error_tolerance']:g} of each interface variable's range) at step "
            f"{report['step_of_max']} (t = {report['time_of_max_s']:.6g} s, "
            f"{report['variable_of_max']}); {report['steps_over_tolerance']} step(s) over the "
            f"tolerance: the results may be inaccurate, {advice}")

"""FMI-independent runtime of the track-ground FMU: variables, modes, steps and snapshots.

The pythonfmu script (``railcosim_track_fmu.py``) is a thin adapter that registers the
variables listed by :meth:`TrackFmuCore.variables` and forwards the FMI calls here, so the
behaviour of the FMU (initialisation, step, discard, rollback) is testable without FMI.

Interface (project contract; z positive downward, x along the track, SI units, force positive
in compression), for contact i = 1..n:

* inputs ``contact[i].x`` (m) and ``contact[i].force`` (N): position and force of wheel i at the
  END of the coming communication step, t + H (the project master's convention, as for the
  vehicle FMU). The values at t are those of the previous step (kept in the state); within the
  step both are taken linear in time between the two, and the modal equations (Eq. 14) are
  updated exactly for that input shape (:mod:`railcosim_fmus.track_ground.dynamics`);
* outputs ``contact[i].rail_z`` (m) = rail deflection under the wheel + irregularity there
  (Eq. 16) and ``contact[i].rail_vz`` (m/s) = its total time derivative following the wheel
  (Eqs. 17 and 21: d(deflection)/dt + v dz_irr/dx, with v the contact's speed over the last
  step), plus the two parts separately and the probes (rail above sleeper k, sleeper k,
  ballast bottom under sleeper k, rail at ``probe_rail_x``, soil surface at ``probe_soil_x``);
* parameters: the study parameters of the track-ground model, the irregularity source and the
  probe points, all fixed after initialisation.

Outputs refer to the FMU's current time. In initialisation mode they describe the static
deflection under the contact forces set so far, at the positions set so far; leaving
initialisation mode fixes that static state as the initial state (no drop transient). After
initialisation, setting inputs changes no output before the next fmi2DoStep.

The parameter ``solver.method`` chooses how the model is stepped in time (:mod:`.solver`):
'modal' (default, the seed paper's complex modes) takes the modal model from the on-disk cache
of :mod:`railcosim_fmus.track_ground.cache` (computed and stored on first use: for the paper's
100-bay track that takes about a minute; ``railcosim track-cache`` precomputes it); 'direct'
integrates the unreduced FE model in time and 'segments' the FE model with its soil reduced
by segments, with no modal model and no cache file (the same inputs, outputs, snapshots and
step Jacobians; ``mode_count`` is 0 for them and ``dof_count`` says what is stepped).
A step that cannot be completed (contact off the track or off
the irregularity profile, non-finite inputs, wrong communication point) leaves the state
untouched and returns a reason, which the FMU reports as fmi2Discard. Snapshots for
fmi2Get/SetFMUstate copy what the setters change in place (inputs, parameter values) on save
and again on restore, and share the modal state and the outputs, which are read-only (a write
into them raises), so one saved state can be restored any number of times.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from railcosim_fmus.fmi_adapter.spec import TIME_TOLERANCE, VariableSpec, grouped
from scipy import interpolate

from .dynamics import MovingLoadTrack, TrackOutputs, TrackState, reuse_default
from .elements import linear_interpolation
from .fmu_parameters import (
    ALIASES,
    LEGACY_PARAMETERS,
    MODEL_PARAMETER_NAMES,
    MODEL_PARAMETERS,
    PRESET,
    StudyParameter,
    method_parameters,
    model_parameters,
    model_value,
)
from .modal import ModalParameters
from .parameters import ParameterError, TrackParameters
from .profile import DefectedProfile, SmoothProfile, read_profile_csv
from .rail_defects import parse_rail_defects
from .solver import Compliance, PreparedTrack, load_modal_model, prepare

__all__ = [
    "DEFAULT_CONTACT_COUNT",
    "MODEL_PARAMETER_NAMES",
    "RUN_PARAMETERS",
    "STUDY_PARAMETERS",
    "StudyParameter",
    "TrackFmuCore",
    "VariableSpec",
    "default_values",
    "load_modal_model",
    "model_parameters",
]

DEFAULT_CONTACT_COUNT = 2
"""Contacts (wheels on the modelled rail) of the default FMU: the paper's bogie."""

DEFAULT_FIRST_CONTACT_X = 9.0023
"""Start value of ``contact[1].x`` (m): wheel 1 of the paper case (the vehicle FMU's default
``first_wheel_position``); contact i starts :data:`DEFAULT_CONTACT_SPACING` * (i - 1) behind,
or at x = 0 if that lies behind the track start (a track built with many contacts still has
outputs for its start inputs, before a host sets them)."""
DEFAULT_CONTACT_SPACING = 2.9
"""Distance between neighbouring default contacts (m): the X2 bogie's wheelbase."""
DEFAULT_CONTACT_FORCE = 18250.0 / 2.0 * 9.81
"""Start value of every ``contact[i].force`` (N): the static wheel load P0/2 g of the vehicle
FMU's default X2000 bogie (Table 1: P0 = 18.25 t, g = 9.81 m/s2), 89 516.25 N, which is the
vehicle FMU's static contact force; with these inputs the track starts from the statics of the
default pair even if a host sets no input before fmi2ExitInitializationMode."""
DEFAULT_SPEED = 200.0 / 3.6
"""Default ``initial_speed`` (m/s): the paper's 200 km/h, the vehicle FMU's default speed."""

_PROBE_GROUPS = ("rail_at_sleeper", "sleeper", "ballast_bottom", "rail", "soil_surface")


_PAPER = TrackParameters.paper("stiff")

# The parameters that set up a run on the model (irregularity, probes, start speed, cache);
# the model parameters are generated from the model's dataclasses (.fmu_parameters).
RUN_PARAMETERS: tuple[StudyParameter, ...] = (
    StudyParameter("irregularity", "String", None, "none",
                   "Vertical rail irregularity: 'none', 'default' (the profile shipped in the "
                   "FMU, 0-80 m, 6 mm peak) or the path of a CSV file (distance m, "
                   "irregularity m positive downward)"),
    StudyParameter("irregularity_offset", "Real", "m", 0.0,
                   "Profile distance at track position x = 0: the irregularity under a wheel "
                   "at x is the profile's value at x + offset"),
    StudyParameter("irregularity_scale", "Real", "1", 1.0,
                   "Factor on the profile's values (e.g. 1e-3 for a profile in mm, -1 for a "
                   "profile positive upward)"),
    StudyParameter("rail_defects", "String", None, "",
                   "Discrete rail defects added to the irregularity, a JSON list of tables "
                   "with a 'kind' (dipped_joint, dip, bump, corrugation) and its fields at "
                   "track positions x (docs/defects.md); empty: none"),
    StudyParameter("probe_sleeper", "Integer", None, 30,
                   "Sleeper k (1-based, the paper's sleeper No. 30) of the probe.rail_at_sleeper, "
                   "probe.sleeper and probe.ballast_bottom outputs"),
    StudyParameter("probe_rail_x", "Real", "m", 19.5,
                   "Track position of the probe.rail outputs (default: midspan after sleeper "
                   "30)"),
    StudyParameter("probe_soil_x", "Real", "m", _PAPER.sleeper_position(30),
                   "Track position of the probe.soil_surface outputs (default: under sleeper "
                   "30; zero on a rigid base)"),
    StudyParameter("initial_speed", "Real", "m/s", DEFAULT_SPEED,
                   "Speed of the contacts at the start time, used only for contact[i].rail_vz "
                   "before the first step (afterwards each step's (x(t+H) - x(t))/H)"),
    StudyParameter("cache_directory", "String", None, "",
                   "Folder of the modal cache files; empty: $RAILCOSIM_CACHE_DIR/modal or the "
                   "user cache folder (~/.cache/railcosim/modal on Linux)"),
)

STUDY_PARAMETERS: tuple[StudyParameter, ...] = (*LEGACY_PARAMETERS, *RUN_PARAMETERS,
                                                *MODEL_PARAMETERS)
"""Every parameter of the track FMU: the legacy flat names, the run settings, then one per
field of the model's dataclasses (structured names)."""

_STUDY = {p.name: p for p in STUDY_PARAMETERS}
_MODEL_NAMES = frozenset(MODEL_PARAMETER_NAMES)
_RUN_NAMES = tuple(p.name for p in RUN_PARAMETERS)
_STORED_DEFAULTS = (PRESET, *_RUN_NAMES)
"""Parameters the core always holds a value of; a model parameter is held once it is set."""
_LEGACY_OWN = frozenset(p.name for p in LEGACY_PARAMETERS) - set(ALIASES) - {PRESET}
"""embankment_modulus and subsoil_modulus: legacy names with values of their own."""


def check_run_parameter(name: str, value: Any) -> None:
    """Check a parameter that does not define the modal model on its own (the model parameters
    are checked by :func:`model_parameters`; the probes and the profile with the model, since
    they depend on it). Raises ParameterError naming it, the value and what is allowed."""
    if name == "initial_speed" and not (math.isfinite(value) and value >= 0.0):
        raise ParameterError(f"initial_speed = {value!r} m/s: must be a finite number >= 0 "
                             "(the contacts travel towards +x)")
    if name in ("irregularity_offset", "irregularity_scale") and not math.isfinite(value):
        raise ParameterError(f"{name} = {value!r}: must be finite")


def default_values() -> dict[str, Any]:
    """FMU parameter name -> default value (every parameter, the aliases included)."""
    return {p.name: p.default for p in STUDY_PARAMETERS}


class _Outputs:
    """Outputs at the FMU's current time (per contact; probes name -> z, v, a).

    Never changed after it is made (read-only arrays, made when first read from the rail
    deflection's arrays and the irregularity's floats), so FMU snapshots share it; the probe
    values are computed when first read if made with ``probe_source`` (a function giving
    them as one list, :meth:`_Probes.flat`)."""

    def __init__(self, deflection: np.ndarray, deflection_rate: np.ndarray,
                 irregularity: list[float], irregularity_rate: list[float],
                 probes: list[float] | None = None,
                 probe_source: Callable[[], list[float]] | None = None) -> None:
        self.deflection = deflection
        self.deflection_rate = deflection_rate
        deflection.setflags(write=False)
        deflection_rate.setflags(write=False)
        self._irregularity = irregularity
        self._irregularity_rate = irregularity_rate
        self._arrays: dict[str, np.ndarray] = {}
        self._probe_list = probes
        self._probe_source = probe_source
        self._contact_list: list[float] | None = None

    def _array(self, name: str, values: Callable[[], list[float]]) -> np.ndarray:
        array = self._arrays.get(name)
        if array is None:
            array = self._arrays[name] = np.array(values(), dtype=float)
            array.setflags(write=False)
        return array

    @property
    def irregularity(self) -> np.ndarray:
        return self._array("irregularity", lambda: self._irregularity)

    @property
    def irregularity_rate(self) -> np.ndarray:
        return self._array("irregularity_rate", lambda: self._irregularity_rate)

    @property
    def rail_z(self) -> np.ndarray:
        """Deflection + irregularity (the sums of :meth:`contact_values`)."""
        return self._array("rail_z", lambda: self.contact_values()[0::4])

    @property
    def rail_vz(self) -> np.ndarray:
        return self._array("rail_vz", lambda: self.contact_values()[1::4])

    def probe_values(self) -> list[float]:
        """The probe outputs as floats, group by group in ``_PROBE_GROUPS`` order, (z, vz, az)
        each (computed on the first call; empty if there are none)."""
        if self._probe_list is None:
            self._probe_list = self._probe_source() if self._probe_source is not None else []
            self._probe_source = None
        return self._probe_list

    @property
    def probes(self) -> dict[str, tuple[float, float, float]]:
        """Probe name -> (z m, vz m/s, az m/s2)."""
        values = self.probe_values()
        return {group: (values[3 * g], values[3 * g + 1], values[3 * g + 2])
                for g, group in enumerate(_PROBE_GROUPS[:len(values) // 3])}

    def contact_values(self) -> list[float]:
        """Per contact i: rail_z, rail_vz, rail_deflection, irregularity, as floats (contact
        by contact; made once)."""
        if self._contact_list is None:
            self._contact_list = [value for d, dr, z, zr in zip(
                self.deflection.tolist(), self.deflection_rate.tolist(), self._irregularity,
                self._irregularity_rate, strict=True) for value in (d + z, dr + zr, d, z)]
        return self._contact_list

    def copy(self) -> _Outputs:
        """An independent copy (new arrays; the probes computed)."""
        return _Outputs(self.deflection.copy(), self.deflection_rate.copy(),
                        list(self._irregularity), list(self._irregularity_rate),
                        list(self.probe_values()))


@dataclass
class _Runtime:
    """Everything an FMU state snapshot must contain."""

    values: dict[str, Any]
    x: np.ndarray
    """Inputs as last set: contact positions at the end of the coming step (at start in init)."""
    force: np.ndarray
    """Inputs as last set: contact forces at the end of the coming step (at start in init)."""
    start_time: float = 0.0
    time: float = 0.0
    initialised: bool = False
    state: TrackState | None = None
    outputs: _Outputs | None = None
    """Outputs at ``time`` after initialisation (before it they are computed on demand)."""

    def copy(self, share: bool = True) -> _Runtime:
        """Independent copy for a snapshot. The inputs and, before the end of initialisation,
        the parameter values are copied (they are changed in place by the setters; parameters
        are fixed afterwards, so shared); the state and the outputs are read-only
        (``TrackState.freeze``, ``_Outputs``), so ``share`` keeps the same objects, which is
        safe however often a snapshot is restored; ``share=False`` copies them too (the
        previous behaviour)."""
        state, outputs = self.state, self.outputs
        if not share:
            state = None if state is None else state.copy().freeze()
            outputs = None if outputs is None else outputs.copy()
        # the parameter values cannot change after initialisation (set_parameter refuses):
        # then shared, else copied
        values = self.values if self.initialised and share else dict(self.values)
        return _Runtime(values=values, x=self.x.copy(), force=self.force.copy(),
                        start_time=self.start_time, time=self.time,
                        initialised=self.initialised, state=state, outputs=outputs)


class _Probes:
    """Where the probe outputs come from in the stepper's outputs, with weights."""

    def __init__(self, params: TrackParameters, soil_x: np.ndarray | None,
                 values: Mapping[str, Any]) -> None:
        k = values["probe_sleeper"]
        params.sleeper_position(k)  # validates k against the number of bays
        length = params.track_length
        for name in ("probe_rail_x", "probe_soil_x"):
            x = values[name]
            if not (math.isfinite(x) and 0.0 <= x <= length):
                raise ParameterError(f"{name} = {x!r} m: must lie on the track [0, {length:g}] m")
        self.sleeper_index = k - 1
        self._picks: tuple[int, ...] | None = None
        self._soil: slice | None = None
        self.rail_x = np.array([params.sleeper_position(k), values["probe_rail_x"]])
        self.soil_nodes: np.ndarray | None = None
        self.soil_weights = np.zeros(2)
        if soil_x is not None and soil_x.size >= 2:
            # The surface displacement is linear between the nodes of the bilinear quads: linear
            # interpolation between the two nodes around x is the FE field itself.
            self.soil_nodes, self.soil_weights = linear_interpolation(soil_x,
                                                                      values["probe_soil_x"])

    def request(self) -> dict[str, np.ndarray]:
        """The ``probes`` argument of MovingLoadTrack and DirectTrack."""
        probes = {"sleeper": np.array([self.sleeper_index]),
                  "ballast_bottom": np.array([self.sleeper_index]), "rail": self.rail_x}
        if self.soil_nodes is not None:
            probes["soil_surface"] = self.soil_nodes
        return probes

    def bind(self, slices: Mapping[str, slice] | None) -> None:
        """Where the probe points lie in the stepper's stacked probe outputs
        (``MovingLoadTrack.probe_slices``; None for a stepper without them)."""
        self._picks, self._soil = None, None
        if slices is None:
            return
        rail = slices["rail"].start
        self._picks = (rail, slices["sleeper"].start, slices["ballast_bottom"].start, rail + 1)
        if self.soil_nodes is not None:
            self._soil = slices["soil_surface"]

    def flat(self, out: TrackOutputs) -> list[float]:
        """The probe values as one list, group by group in ``_PROBE_GROUPS`` order, (z m,
        vz m/s, az m/s2) each: the numbers of :meth:`values` (from the stacked probe outputs
        when the stepper has them: the same elements and the same soil sums)."""
        stack = out.probe_stack() if self._picks is not None else None
        if stack is None:
            values = self.values(out)
            return [value for group in _PROBE_GROUPS for value in values[group]]
        z, v, a = stack
        zl, vl, al = z.tolist(), v.tolist(), a.tolist()
        result: list[float] = []
        assert self._picks is not None
        for i in self._picks:
            result += (zl[i], vl[i], al[i])
        if self._soil is not None:
            w, cut = self.soil_weights, self._soil
            result += (float(w @ z[cut]), float(w @ v[cut]), float(w @ a[cut]))
        else:
            result += (0.0, 0.0, 0.0)
        return result

    def values(self, out: TrackOutputs) -> dict[str, tuple[float, float, float]]:
        """Probe name -> (z m, vz m/s, az m/s2)."""
        p = out.probes

        def pick(group: str, index: int) -> tuple[float, float, float]:
            return (float(p[group]["z"][index]), float(p[group]["v"][index]),
                    float(p[group]["a"][index]))

        result = {"rail_at_sleeper": pick("rail", 0), "sleeper": pick("sleeper", 0),
                  "ballast_bottom": pick("ballast_bottom", 0), "rail": pick("rail", 1)}
        if self.soil_nodes is not None:
            w = self.soil_weights
            s = p["soil_surface"]
            result["soil_surface"] = (float(w @ s["z"]), float(w @ s["v"]), float(w @ s["a"]))
        else:
            result["soil_surface"] = (0.0, 0.0, 0.0)
        return result


class _RailSurface:
    """The irregularity under the contacts: scale * z(x + offset) and its rate (Eq. 21)."""

    def __init__(self, values: Mapping[str, Any], default_profile: Path | None,
                 reuse: bool = True) -> None:
        self.reuse = reuse
        self._values: dict[bytes, tuple[list[float], list[float]]] = {}
        source = str(values["irregularity"]).strip()
        self.offset = float(values["irregularity_offset"])
        self.scale = float(values["irregularity_scale"])
        for name in ("irregularity_offset", "irregularity_scale"):
            check_run_parameter(name, values[name])
        self.profile: SmoothProfile | DefectedProfile | None = None
        defects = parse_rail_defects(str(values.get("rail_defects", "")))
        if source.lower() not in ("", "none"):
            if source.lower() == "default":
                if default_profile is None or not Path(default_profile).is_file():
                    raise ParameterError("irregularity = 'default': no default profile is "
                                         f"packed with this FMU (looked for {default_profile})")
                path = Path(default_profile)
            else:
                path = Path(source)
            self.profile = SmoothProfile(read_profile_csv(path))
        if defects.defects:
            # the defects lie at track positions: the surface is evaluated in track
            # coordinates, with the irregularity's offset and scale inside it
            self.profile = DefectedProfile(self.profile, self.offset, self.scale, defects)
            self.offset, self.scale = 0.0, 1.0
        self._pieces: _SplinePieces | None = None
        if type(self.profile) is SmoothProfile:
            self._pieces = _SplinePieces(self.profile)

    def covers(self, x: list[float]) -> bool:
        """Whether every position lies on the profile (the test of :meth:`check`)."""
        if self.profile is None:
            return True
        start, end, offset = self.profile.start, self.profile.end, self.offset
        return all(start <= xi + offset <= end for xi in x)

    def check(self, x: np.ndarray | list[float]) -> str | None:
        """None, or why a contact position lies outside the profile."""
        if self.profile is None:
            return None
        for i, xi in enumerate(x):
            d = xi + self.offset
            if not self.profile.start <= d <= self.profile.end:
                return (f"contact[{i + 1}].x = {float(xi)!r} m is outside the irregularity "
                        f"profile: profile distance x + offset = {float(d)!r} m not in "
                        f"[{self.profile.start!r}, {self.profile.end!r}] m")
        return None

    def evaluate(self, x: np.ndarray, speed: np.ndarray | float
                 ) -> tuple[list[float], list[float]]:
        """(irregularity m, its rate v dz/dx m/s) under contacts at x moving at ``speed``, as
        floats (the numbers of the arrays scale z(x + offset) and their slope times speed).

        The profile's value and slope at the last few exact positions are kept (a master's
        passes over one step ask for the same positions); ``reuse = False`` recomputes."""
        if self.profile is None:
            zeros = [0.0] * x.size
            return zeros, zeros
        key = x.tobytes()
        found = self._values.get(key) if self.reuse else None
        if found is None:
            if self._pieces is not None and self.reuse and x.size <= _FEW_POINTS:
                # the profile's value and slope on floats (the positions were checked)
                values, slopes = self._pieces.evaluate([xi + self.offset for xi in x.tolist()])
                found = ([self.scale * z for z in values], [self.scale * z for z in slopes])
            else:
                d = x + self.offset
                found = ((self.scale * self.profile.irregularity(d)).tolist(),
                         (self.scale * self.profile.slope(d)).tolist())
            if self.reuse:
                if len(self._values) >= 8:
                    self._values.pop(next(iter(self._values)))
                self._values[key] = found
        speeds = (speed.tolist() if isinstance(speed, np.ndarray) and speed.ndim
                  else [float(speed)] * len(found[1]))  # a scalar: every contact's speed
        return found[0], [slope * v for slope, v in zip(found[1], speeds, strict=True)]


_FEW_POINTS = 8
"""Up to this many contacts the rail surface evaluates its spline on Python floats."""


class _SplinePieces:
    """A ``SmoothProfile``'s z(x) and dz/dx at a few points on Python floats, the numbers of
    its scipy splines bit for bit (the same not-a-knot spline of the profile's samples, the
    same interval search and the same sum of the pieces' powers as scipy's PPoly evaluation,
    on IEEE doubles; tested): a tenth of the cost of two spline calls with their range
    checks for two contacts (issue 15). The positions must lie on the profile."""

    def __init__(self, profile: SmoothProfile) -> None:
        spline = interpolate.CubicSpline(profile.profile.distance, profile.profile.irregularity)
        self.breaks = spline.x.tolist()
        self.last = len(self.breaks) - 2
        self.value = spline.c.T.tolist()
        self.slope = spline.derivative(1).c.T.tolist()

    @staticmethod
    def _sum(coefficients: list[float], s: float) -> float:
        # scipy's evaluate_poly1: terms from the constant up, powers of s accumulated
        result, power = 0.0, 1.0
        for c in reversed(coefficients):
            result = result + c * power
            power *= s
        return result

    def evaluate(self, distances: list[float]) -> tuple[list[float], list[float]]:
        """(z m, dz/dx) at the profile distances (m)."""
        values, slopes = [], []
        for d in distances:
            i = min(max(bisect_right(self.breaks, d) - 1, 0), self.last)
            s = d - self.breaks[i]
            values.append(self._sum(self.value[i], s))
            slopes.append(self._sum(self.slope[i], s))
        return values, slopes


class _Setup:
    """Everything built from the parameters (constant after initialisation, not in snapshots)."""

    def __init__(self, values: Mapping[str, Any], params: TrackParameters,
                 prepared: PreparedTrack, default_profile: Path | None, reuse: bool = True
                 ) -> None:
        check_run_parameter("initial_speed", values["initial_speed"])
        self.params = params
        self.prepared = prepared
        self.probes = _Probes(params, prepared.soil_surface_x, values)
        self.track = prepared.stepper(self.probes.request(), params, reuse)
        self.probes.bind(self.track.probe_slices if isinstance(self.track, MovingLoadTrack)
                         else None)
        if reuse and isinstance(self.track, MovingLoadTrack):
            # a master's repeated passes over a step from its affine form (dynamics.py)
            self.track.affine = True
        self.surface = _RailSurface(values, default_profile, reuse)
        self._compliance: Compliance | None = None

    @property
    def compliance(self) -> Compliance:
        """The step compliance of ``track`` (made on first use)."""
        if self._compliance is None:
            self._compliance = self.prepared.compliance(self.track)
        return self._compliance


def _kept(array: np.ndarray) -> np.ndarray:
    """``array`` if it is read-only (it cannot change), else a copy."""
    return array if not array.flags.writeable else array.copy()


def _off_track(x: np.ndarray | list[float], length: float) -> str | None:
    """None, or which contact lies outside the modelled track [0, length]."""
    for i, xi in enumerate(x):
        if not 0.0 <= xi <= length:
            return (f"contact[{i + 1}].x = {float(xi)!r} m is outside the modelled track "
                    f"[0, {length:g}] m")
    return None


class TrackFmuCore:
    """Runtime behind the track FMU for ``contact_count`` contacts (fixed when built).

    Args:
        contact_count: number of wheel-rail contacts (inputs/outputs contact[1..n]).
        default_profile: CSV file used for ``irregularity = 'default'`` (the FMU passes the
            copy in its resources).
        log: receives informational messages (the method, the model prepared: loaded, reduced
            or assembled, where, how long).
    """

    def __init__(self, contact_count: int = DEFAULT_CONTACT_COUNT, *,
                 default_profile: Path | str | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        if isinstance(contact_count, bool) or not isinstance(contact_count, int) or \
                contact_count < 1:
            raise ValueError(f"contact_count = {contact_count!r}: must be an integer >= 1")
        self._n = contact_count
        self._default_profile = None if default_profile is None else Path(default_profile)
        self._log = log
        self._run = _Runtime(
            values={name: _STUDY[name].default for name in _STORED_DEFAULTS},
            x=np.maximum(DEFAULT_FIRST_CONTACT_X
                         - DEFAULT_CONTACT_SPACING * np.arange(contact_count), 0.0),
            force=np.full(contact_count, DEFAULT_CONTACT_FORCE))
        self._reuse = reuse_default()
        """Reuse position-dependent work, lazy probes, shared read-only snapshots (issue 15);
        False (RAILCOSIM_REUSE=0): the previous path, for comparisons."""
        self._model_cache: tuple[tuple, TrackParameters, PreparedTrack] | None = None
        self._resolved_cache: tuple[tuple, tuple[TrackParameters, ModalParameters]] | None = \
            None
        self._setup_cache: tuple[tuple, _Setup] | None = None
        self._init_outputs: _Outputs | None = None
        self._init_failure: str | None = None
        # the last step (end positions, speeds, h, previous h; part of the FMU state) and its
        # compliance, for the step-Jacobian outputs (compliance.py)
        self._last_step: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self._step_jacobian: tuple[Any, np.ndarray, np.ndarray] | None = None
        # the step compliance as Python floats for the jacobian.* getters, with the step and
        # the kept Jacobian it belongs to (n^2 getters per matrix read it: 512 at 16 contacts)
        self._compliance_floats: tuple[Any, Any, list[float]] | None = None
        self._last_jacobian: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None
        """The stepper's own Jacobian of the last step, if it has one (affine form)."""

    # ----------------------------------------------------------------- parameters and model
    @property
    def contact_count(self) -> int:
        return self._n

    def parameter_values(self) -> dict[str, Any]:
        """The values held: the run settings, the preset and every model parameter set (an
        alias under the structured name it stands for)."""
        return dict(self._run.values)

    def _model_values(self) -> dict[str, Any]:
        return {k: v for k, v in self._run.values.items() if k in _MODEL_NAMES}

    def _model_key(self) -> tuple:
        return tuple(sorted(self._model_values().items(), key=lambda item: item[0]))

    def model_parameters(self) -> tuple[TrackParameters, ModalParameters]:
        """Track and modal parameters for the current values (ParameterError if not allowed)."""
        return model_parameters(self._model_values())

    def _resolved(self) -> tuple[TrackParameters, ModalParameters]:
        """The parameters the getters show: those of the current values or, while they are
        not allowed, those of the preset alone (or the defaults)."""
        key = self._model_key()
        if self._resolved_cache is None or self._resolved_cache[0] != key:
            try:
                resolved = self.model_parameters()
            except ParameterError:
                try:
                    resolved = model_parameters({PRESET: self._run.values[PRESET]})
                except ParameterError:
                    resolved = model_parameters({})
            self._resolved_cache = (key, resolved)
        return self._resolved_cache[1]

    def parameter_value(self, name: str) -> Any:
        """The value of FMU parameter ``name``: as set, else as the model has it."""
        values = self._run.values
        if name in values:
            return values[name]
        target = ALIASES.get(name)
        if target is not None and target in values:
            return values[target]
        if name in _LEGACY_OWN:  # embankment_modulus, subsoil_modulus: their defaults
            return _STUDY[name].default
        return model_value(target or name, self._resolved())

    def _model(self) -> tuple[TrackParameters, PreparedTrack]:
        values = self._run.values
        key = (self._model_key(), values["cache_directory"])
        if self._model_cache is None or self._model_cache[0] != key:
            params, modal = self.model_parameters()
            choice = method_parameters(self._model_values())
            prepared = prepare(choice, params, modal, values["cache_directory"], self._log)
            if self._log is not None:
                self._log(prepared.summary)
            self._model_cache = (key, params, prepared)
        return self._model_cache[1], self._model_cache[2]

    def setup(self) -> _Setup:
        """Model, probes and irregularity for the current parameter values (cached; the model
        is prepared again (the modal model loaded, the FE model assembled) only when a
        parameter it depends on changed)."""
        if self._run.initialised and self._setup_cache is not None:
            return self._setup_cache[1]  # parameters are fixed after initialisation
        key = tuple(self._run.values.items())
        if self._setup_cache is None or self._setup_cache[0] != key:
            params, prepared = self._model()
            self._setup_cache = (key, _Setup(self._run.values, params, prepared,
                                             self._default_profile, self._reuse))
        return self._setup_cache[1]

    def set_parameter(self, name: str, value: Any) -> None:
        """Set a parameter before the end of initialisation (refused afterwards). An alias
        sets the structured parameter it stands for."""
        if name not in _STUDY:
            raise ValueError(f"{name!r} is not a parameter of the track FMU")
        if self._run.initialised:
            raise ValueError(f"{name} is a fixed parameter: it cannot change after "
                             "initialisation")
        kind = _STUDY[name].type
        if kind == "Real":
            value = float(value)
        elif kind == "Integer":
            value = int(value)
        elif kind == "Boolean":
            value = bool(value)
        else:
            value = str(value)
        self._run.values[ALIASES.get(name, name)] = value
        self._init_outputs = None

    # ----------------------------------------------------------------------------- inputs
    def set_input(self, quantity: str, index: int, value: float) -> None:
        """Set contact[index + 1].x ('x') or .force ('force'): end-of-step values."""
        target = self._run.x if quantity == "x" else self._run.force
        target[index] = float(value)
        if not self._run.initialised:
            self._init_outputs = None

    def input_value(self, quantity: str, index: int) -> float:
        return float((self._run.x if quantity == "x" else self._run.force)[index])

    # ---------------------------------------------------------------------------- outputs
    def _compose(self, setup: _Setup, state: TrackState, out: TrackOutputs) -> _Outputs:
        irregularity, rate = setup.surface.evaluate(state.x, state.speed)
        if self._reuse:  # probes when first read (a master reads them once per step)
            return _Outputs(out.rail_z, out.rail_vz, irregularity, rate,
                            probe_source=lambda: setup.probes.flat(out))
        return _Outputs(deflection=np.array(out.rail_z, copy=True),
                        deflection_rate=np.array(out.rail_vz, copy=True),
                        irregularity=irregularity, irregularity_rate=rate,
                        probes=setup.probes.flat(out))

    def _static_state(self, setup: _Setup) -> TrackState:
        run = self._run
        for i in range(self._n):
            if not (math.isfinite(run.x[i]) and math.isfinite(run.force[i])):
                raise ValueError(f"contact[{i + 1}] inputs must be finite, got x = "
                                 f"{float(run.x[i])!r} m, force = {float(run.force[i])!r} N")
        reason = _off_track(run.x, setup.params.track_length) or setup.surface.check(run.x)
        if reason is not None:
            raise ValueError(reason)
        return setup.track.static_state(run.x, run.force, speed=run.values["initial_speed"])

    def current_outputs(self) -> _Outputs:
        """Outputs at the current time (static ones while in initialisation mode)."""
        if self._run.initialised:
            assert self._run.outputs is not None
            return self._run.outputs
        if self._init_outputs is None:
            setup = self.setup()
            state = self._static_state(setup)
            self._init_outputs = self._compose(setup, state, setup.track.outputs(state))
        return self._init_outputs

    def track_length(self) -> float:
        """bays * sleeper spacing, m (no model needed)."""
        return self.model_parameters()[0].track_length

    # ------------------------------------------------------------------------------ modes
    def setup_experiment(self, start_time: float) -> None:
        self._run.start_time = float(start_time)
        self._run.time = float(start_time)

    def exit_initialisation(self) -> str | None:
        """Fix the static state under the inputs set in initialisation as the initial state.

        Returns None, or the reason why the parameters or inputs admit no initial state (the
        FMU then stays uninitialised and discards every step with that reason).
        """
        try:
            setup = self.setup()
            state = self._static_state(setup)
            outputs = self._compose(setup, state, setup.track.outputs(state))
        except (ValueError, OSError) as error:  # ParameterError and ProfileFileError included
            self._init_failure = f"initialisation failed: {error}"
            return self._init_failure
        self._init_failure = None
        run = self._run
        run.state = state
        run.outputs = outputs
        run.time = run.start_time
        run.initialised = True
        self._init_outputs = None
        return None

    def do_step(self, current_time: float, step_size: float) -> str | None:
        """Advance one communication step; return None on success or the reason of a discard.

        On a discard nothing changes: the FMU stays at ``current_time`` with its state there.
        """
        run = self._run
        if not run.initialised:
            return self._init_failure or "doStep called before the end of initialisation"
        tolerance = TIME_TOLERANCE * max(1.0, abs(run.time))
        if not (math.isfinite(current_time) and abs(current_time - run.time) <= tolerance):
            return (f"doStep at communication point {current_time!r} s but the FMU is at "
                    f"{run.time!r} s (restore a state or step from the FMU's time)")
        if not (math.isfinite(step_size) and step_size > 0.0):
            return f"step size {step_size!r} s: must be a finite positive number"
        xs, forces = run.x.tolist(), run.force.tolist()
        setup = self.setup()
        length = setup.params.track_length
        # one check of every input (a NaN or infinite x fails the range test too); the
        # reason, if any, from the checks one by one
        if not (all(0.0 <= x <= length for x in xs) and all(map(math.isfinite, forces))
                and setup.surface.covers(xs)):
            where = f"step from t = {current_time!r} s over {step_size!r} s not completed"
            for i in range(self._n):
                if not math.isfinite(xs[i]):
                    return f"{where}: contact[{i + 1}].x = {xs[i]!r} m is not finite"
                if not math.isfinite(forces[i]):
                    return f"{where}: contact[{i + 1}].force = {forces[i]!r} N is not finite"
            reason = _off_track(xs, length) or setup.surface.check(xs)
            assert reason is not None
            return f"{where}: {reason}"
        assert run.state is not None
        try:
            state, out = setup.track.step(run.state, run.x, run.force, step_size)
            outputs = self._compose(setup, state, out)
        except ValueError as error:  # names the contact and its position
            return (f"step from t = {current_time!r} s over {step_size!r} s not completed: "
                    f"{error}")
        # the step's positions and speeds are read-only in the state: shared, not copied
        self._last_step = (_kept(state.x), _kept(state.speed), float(step_size),
                           float(run.state.previous_step))
        self._last_jacobian = out.jacobian
        run.state = state
        run.outputs = outputs
        run.time = current_time + step_size
        return None

    # ---------------------------------------------------------------------- FMU snapshots
    def snapshot(self) -> dict[str, Any]:
        """Independent copy of the complete mutable state (for fmi2GetFMUstate): inputs and
        parameter values copied, the read-only state and outputs shared."""
        return {"runtime": self._run.copy(self._reuse), "init_failure": self._init_failure,
                "last_step": self._last_step,  # immutable: the step Jacobian's data
                "last_jacobian": self._last_jacobian}

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Restore a snapshot, copying it again so it can be restored any number of times."""
        self._run = snapshot["runtime"].copy(self._reuse)
        self._init_failure = snapshot["init_failure"]
        self._init_outputs = None
        self._last_step = snapshot.get("last_step")
        self._last_jacobian = snapshot.get("last_jacobian")

    # ------------------------------------------------------------------ step Jacobian
    def step_compliance(self) -> tuple[np.ndarray, np.ndarray]:
        """(d rail_z / d force, d rail_vz / d force) of the last completed step, (n, n) with
        [i, j] = d contact[i + 1].<output> / d contact[j + 1].force (compliance.py); zeros
        before the first step."""
        if self._last_step is None:
            zeros = np.zeros((self._n, self._n))
            return zeros, zeros
        if self._last_jacobian is not None:
            return self._last_jacobian()
        if self._step_jacobian is None or self._step_jacobian[0] is not self._last_step:
            # the method's own (solver.PreparedTrack.compliance); with hanging sleepers and
            # 'modal', that of the track without their unilateral supports
            d_z, d_vz = self.setup().compliance(*self._last_step)
            self._step_jacobian = (self._last_step, d_z, d_vz)
        return self._step_jacobian[1], self._step_jacobian[2]

    def compliance_values(self) -> tuple[list[list[float]], list[list[float]]]:
        """:meth:`step_compliance` as nested lists of floats (from :meth:`compliance_list`)."""
        flat, n = self.compliance_list(), self._n
        return ([flat[i * n:(i + 1) * n] for i in range(n)],
                [flat[(n + i) * n:(n + i + 1) * n] for i in range(n)])

    def compliance_list(self) -> list[float]:
        """:meth:`step_compliance` as one list of floats, d rail_z / d force then
        d rail_vz / d force, row by row; made once per step (the ``jacobian.*`` getters'
        group source: 2 n^2 values, 512 at 16 contacts)."""
        cached = self._compliance_floats
        if cached is not None and cached[0] is self._last_step and (
                cached[1] is self._last_jacobian):
            return cached[2]
        d_z, d_vz = self.step_compliance()
        values = d_z.ravel().tolist() + d_vz.ravel().tolist()
        self._compliance_floats = (self._last_step, self._last_jacobian, values)
        return values

    def step_jacobian_declaration(self) -> tuple[list[tuple[str, str, str]], list[str]]:
        """What the FMU declares in its StepJacobian vendor annotation (docs/orchestrator.md,
        "Interface Jacobian"): (output, input, variable holding the derivative) triples; the
        derivatives with respect to the positions are not declared (unknown)."""
        n = self._n
        derivatives = [(f"contact[{i + 1}].{output}", f"contact[{j + 1}].force",
                        f"jacobian.{output}_force[{i + 1},{j + 1}]")
                       for output in ("rail_z", "rail_vz") for i in range(n) for j in range(n)]
        return derivatives, []

    # -------------------------------------------------------------------------- variables
    def variables(self) -> list[tuple[VariableSpec, Callable[[], Any], Callable | None]]:
        """All FMU variables with their getter and setter (None for outputs)."""
        table: list[tuple[VariableSpec, Callable[[], Any], Callable | None]] = []
        n = self._n

        # getter: Callable[..., Any] because mypy cannot infer the lambdas below, which bind
        # loop values as default arguments, against Callable[[], Any]
        def add(spec: VariableSpec, getter: Callable[..., Any], setter: Callable | None) -> None:
            table.append((spec, getter, setter))

        add(VariableSpec("contact_count", "local", "constant", None,
                         "Number of wheel-rail contacts (fixed when the FMU is built)",
                         "Integer"), lambda: n, None)
        for p in STUDY_PARAMETERS:
            text = f"{p.description} [{p.source}]" if p.source else p.description
            add(VariableSpec(p.name, "parameter", "fixed", p.unit, text, p.type),
                lambda name=p.name: self.parameter_value(name),
                lambda value, name=p.name: self.set_parameter(name, value))
        add(VariableSpec("track_length", "calculatedParameter", "fixed", "m",
                         "Length of the modelled track, bays * sleeper spacing; contacts must "
                         "stay in [0, track_length]"), self.track_length, None)
        add(VariableSpec("mode_count", "calculatedParameter", "fixed", None,
                         "Complex modal coordinates of the reduced model (conjugate pairs "
                         "counted once); 0 for solver.method 'direct' and 'segments' (no "
                         "modes)", "Integer"),
            lambda: self.setup().prepared.mode_count, None)
        add(VariableSpec("dof_count", "calculatedParameter", "fixed", None,
                         "Coordinates stepped in time: the complex modal coordinates for "
                         "solver.method 'modal' (= mode_count), the FE system's degrees of "
                         "freedom for 'direct' (unreduced) and 'segments' (soil reduced)",
                         "Integer"),
            lambda: self.setup().prepared.dof_count, None)
        for i in range(n):
            c = f"contact[{i + 1}]"
            add(VariableSpec(f"{c}.x", "input", "continuous", "m",
                             f"Position of wheel {i + 1} along the track at the end of the "
                             "coming step (linear in time within the step)"),
                lambda i=i: self.input_value("x", i),
                lambda value, i=i: self.set_input("x", i, value))
            add(VariableSpec(f"{c}.force", "input", "continuous", "N",
                             f"Wheel-rail force of wheel {i + 1} on the rail at the end of the "
                             "coming step, positive in compression (linear in time within "
                             "the step)"),
                lambda i=i: self.input_value("force", i),
                lambda value, i=i: self.set_input("force", i, value))
        per_contact = (
            ("rail_z", "m", "Rail surface z under wheel {k}: rail deflection plus irregularity "
             "(Eq. 16), downward positive"),
            ("rail_vz", "m/s", "Total time derivative of rail_z following wheel {k} at its "
             "speed over the last step (Eqs. 17, 21)"),
            ("rail_deflection", "m", "Rail deflection under wheel {k} (irregularity excluded), "
             "downward positive"),
            ("irregularity", "m", "Irregularity under wheel {k} (scaled profile), downward "
             "positive"),
        )  # in the order of _Outputs.contact_values
        def contact_source() -> list[float]:
            return self.current_outputs().contact_values()

        for i in range(n):
            for k, (suffix, unit, text) in enumerate(per_contact):
                add(VariableSpec(f"contact[{i + 1}].{suffix}", "output", "continuous", unit,
                                 text.format(k=i + 1)), grouped(contact_source, 4 * i + k),
                    None)
        jacobian_source = self.compliance_list  # one object: the glue reads it once per call
        for which, (output, unit) in enumerate((("rail_z", "m/N"), ("rail_vz", "m/(s.N)"))):
            for i in range(n):
                for j in range(n):
                    add(VariableSpec(f"jacobian.{output}_force[{i + 1},{j + 1}]", "output",
                                     "continuous", unit,
                                     f"d contact[{i + 1}].{output} / d contact[{j + 1}].force "
                                     "over the last step (end-of-step forces, the state at "
                                     "its start and the positions fixed; compliance.py); 0 "
                                     "before the first step"),
                        grouped(jacobian_source, (which * n + i) * n + j), None)
        probe_text = {
            "rail_at_sleeper": "rail (deflection, no irregularity) above sleeper probe_sleeper",
            "sleeper": "sleeper probe_sleeper",
            "ballast_bottom": "ballast bottom (subsoil surface under the sleeper footprint) "
                              "under sleeper probe_sleeper; zero on a rigid base",
            "rail": "rail (deflection, no irregularity) at probe_rail_x",
            "soil_surface": "subsoil surface at probe_soil_x; zero on a rigid base",
        }
        def probe_source() -> list[float]:
            return self.current_outputs().probe_values()

        for g, group in enumerate(_PROBE_GROUPS):
            for j, (suffix, unit, kind) in enumerate((("z", "m", "displacement"),
                                                      ("vz", "m/s", "velocity"),
                                                      ("az", "m/s2", "acceleration"))):
                note = (" (modal part only: the static correction's share needs d2F/dt2)"
                        if suffix == "az" else "")
                add(VariableSpec(f"probe.{group}.{suffix}", "output", "continuous", unit,
                                 f"Vertical {kind} of the {probe_text[group]}, downward "
                                 f"positive{note}"),
                    grouped(probe_source, 3 * g + j), None)
        return table

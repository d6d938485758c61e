"""Time stepping of the modal track-ground model under moving wheel loads (paper Eqs. 13-21).

Physics as a function of explicit state: ``TrackState`` holds the modal coordinates and the
contact loads and positions at the current time; ``step(model, state, x_end, f_end, h)``
returns the state at the end of a step of length h together with the outputs there.

Within a step the contact positions move linearly between their start and end values, and
the modal load g_n(t) = sum_i shape_n(x_i(t)) F_i(t) that the contacts produce is taken as the
quadratic through its values at the end of the step, its start and the start of the step
before (the first step after a start from statics: linear). For that load the update of each
uncoupled modal equation (Eq. 14 with a_n = 1), dq_n/dt = lambda_n q_n + g_n(t), is exact
(``exponential_step_coefficients``, ``quadratic_step_coefficient``): the step size limits only
how well the interpolant follows the true load history, never the stability or the modal
dynamics. The end-of-step load rate dg/dt and force rate dF/dt are the interpolants' slopes at
the end, second-order accurate, so the probe accelerations q'' = lambda q' + dg/dt converge
faster than with a linear load (whose mean rate is a first-order dg/dt). The rate must be the
derivative of the very load the modal state followed: any other estimate gives the
quasi-static pseudo-modes (|lambda| h >> 1, q ~ -g / lambda) a spurious acceleration of the
size of the rate's error. The load position's
motion within the step enters through g at the step ends; at 55.6 m/s and 0.1 ms steps the
load moves 5.6 mm, 3 % of a rail element.

Outputs at the end of the step (z positive downward):
- rail deflection under each contact, w_i = Re(sum_n weight_n N(x_i) P_n q_n) + sum_j
  G(x_i, x_j) F_j with G the residual flexibility (static correction),
- its total time derivative for the moving contact (Eq. 17): dw/dt = partial_t w + v_i dw/dx,
- probes: displacement, velocity and acceleration of sleepers, the ballast bottom and the
  soil surface (the residual part enters displacement and velocity, the latter with the rate
  of the residual flexibility as the contacts move; its acceleration term, which needs
  d2F/dt2, is left out, as in the monolithic reference).

Cost (issue 15). A master iterating a step calls ``step`` several times from the same state
with the same end positions and other forces. Everything that depends on the positions alone
(the element search, the modal rows and their slopes, the residual flexibilities between the
contacts and to the probes: :class:`ContactGeometry`) is computed once per set of positions,
keyed on their exact values, and reused; any other position is a fresh computation. The probe
outputs are computed when first read (``TrackOutputs.probes``), so a pass whose probes nobody
reads does not pay for them. States and geometries are read-only (numpy ``writeable = False``):
a snapshot can share them, and writing into one fails loudly instead of corrupting a saved
state. ``MovingLoadTrack(..., reuse=False)`` (or ``RAILCOSIM_REUSE=0``) computes
everything afresh in every call, the previous behaviour, for comparisons; the numbers are the
same bit for bit.

Affine passes (issue 15; ``affine=True``, which the track FMU sets). For a given start state,
end positions and h the step is affine in the end forces (:mod:`.compliance`): the first call
computes it as above and keeps its outputs and Jacobian (:class:`_StepPlan`; compiled, one
kernel call, ``kernels_numba.first_pass``, gives the step, its rail outputs and its Jacobian);
a repeated call with other forces, a master's
next pass, costs a (2P, P) product, and its state's modal arrays are computed only when read
(:class:`_PendingTrackState`: by the next step, the probes or a copy), by the same loop
(compiled: ``kernels_numba.modal_state``, one call, one returned array), so
they equal a direct step's. Outputs agree with a direct step to round-off (tested to 1e-12,
measured 2e-15); end positions within :data:`SAME_POSITION_ULPS` ulps of a kept step's are
that step (see :class:`MovingLoadTrack`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import TypeVar

import numpy as np

from .compliance import assemble_compliance
from .kernels import (
    compiled_contact_geometry,
    compiled_first_pass,
    compiled_modal_state,
    compiled_modal_step,
    modal_jacobian_numpy,
    modal_step_numpy,
    probe_outputs_numpy,
)
from .modal import ModalModel, exponential_step_coefficients, quadratic_step_coefficient
from .rail import ModalRail, RailLocation

__all__ = ["ArrayState", "TrackState", "TrackOutputs", "ContactGeometry", "MovingLoadTrack",
           "reuse_default"]

_GEOMETRY_CACHE_SIZE = 8
"""Position sets whose geometry is kept (a step needs one; a few more cover rollbacks)."""

_ULP = float(np.finfo(float).eps)
_EMPTY = np.zeros(0)
_EMPTY.flags.writeable = False

_PLAN_CACHE_SIZE = 4
"""Steps (start state, end positions, h) whose affine form is kept for repeated passes."""

_FUSED_JACOBIAN_CONTACTS = 4
"""Up to this many contacts the compiled first pass computes the step's Jacobian in the same
call (``kernels_numba.first_pass``; it adds less than a half); with more, the Jacobian (P^2
sums over the modes) is made when first needed, by BLAS."""

SAME_POSITION_ULPS = 4
"""With ``affine``: end positions within this many units in the last place (of max(|x|, 1 m))
of a kept step's are that step's positions (see :class:`MovingLoadTrack`)."""


def _modal_state_numpy(*args: object) -> tuple[np.ndarray, ...]:
    """(q, g, dg/dt, dq/dt) of :func:`.kernels.modal_step_numpy`."""
    return modal_step_numpy(*args)[:4]  # type: ignore[arg-type]


def reuse_default() -> bool:
    """Whether position-dependent work is reused across calls: True unless the environment
    variable ``RAILCOSIM_REUSE`` is ``0`` (the previous, recompute-everything path)."""
    return os.environ.get("RAILCOSIM_REUSE", "1").strip() != "0"


def _frozen(array: np.ndarray) -> np.ndarray:
    """``array`` made read-only (in place; returned for chaining). ``setflags``: half the
    cost of ``array.flags.writeable = False``, which makes a flags object first (issue 15)."""
    array.setflags(write=False)
    return array


def _shared(array: np.ndarray) -> np.ndarray:
    """``array`` itself if it is read-only (it cannot change: safe to share), else a copy."""
    return array if not array.flags.writeable else array.copy()


class ArrayState:
    """Copy and freeze of a dataclass state whose fields are numpy arrays and one float,
    ``previous_step`` (``TrackState``, ``direct.DirectState``)."""

    def copy(self: _S) -> _S:
        """A deep copy (new, writeable arrays)."""
        arrays = {f.name: np.array(getattr(self, f.name), copy=True)
                  for f in fields(self)  # type: ignore[arg-type]
                  if f.name != "previous_step"}
        return type(self)(**arrays,  # type: ignore[call-arg]
                          previous_step=float(self.previous_step))  # type: ignore[attr-defined]

    def freeze(self: _S) -> _S:
        """Make every array read-only (in place) and return self: a frozen state can be shared
        by FMU snapshots without copying, since nothing may change it afterwards."""
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
        return self

    @property
    def frozen(self) -> bool:
        """True if no array of the state can be written."""
        return not any(getattr(self, f.name).flags.writeable
                       for f in fields(self)  # type: ignore[arg-type]
                       if isinstance(getattr(self, f.name), np.ndarray))


_S = TypeVar("_S", bound=ArrayState)


@dataclass
class TrackState(ArrayState):
    """Explicit state of the modal track at one instant.

    Attributes:
        q: (m,) complex modal coordinates.
        x: (n_contacts,) contact positions, m.
        force: (n_contacts,) contact forces, N (compression positive, acting downward on the
            rail).
        modal_load: (m,) complex g_n at this instant (from x and force).
        force_rate: (n_contacts,) dF/dt at this instant (slope of the interpolant), N/s.
        speed: (n_contacts,) dx/dt over the last step, m/s.
        modal_load_rate: (m,) dg/dt at this instant (slope of the interpolant).
        previous_load: (m,) g_n at the start of the last step.
        previous_force: (n_contacts,) contact forces at the start of the last step, N.
        previous_step: length of the last step, s (0 after a start from statics: no history).
    """

    q: np.ndarray
    x: np.ndarray
    force: np.ndarray
    modal_load: np.ndarray
    force_rate: np.ndarray
    speed: np.ndarray
    modal_load_rate: np.ndarray
    previous_load: np.ndarray
    previous_force: np.ndarray
    previous_step: float = 0.0
    # forces of the hanging sleepers' supports (supports.py; empty without): at this
    # instant, their rate and at the start of the last step, N, N/s, N
    support_force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    support_force_rate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    previous_support_force: np.ndarray = field(default_factory=lambda: np.zeros(0))

class TrackOutputs:
    """Outputs at one instant (SI units, z positive downward).

    Attributes:
        rail_z: (n_contacts,) rail deflection under each contact, m (irregularity excluded).
        rail_vz: (n_contacts,) its total time derivative following the contact, m/s.
        probes: name -> dict with 'z' (m), 'v' (m/s), 'a' (m/s^2) arrays for the probe points;
            computed on first access if the outputs were made with ``probe_source`` or
            ``probe_stack`` (the same numbers as if computed at once: the state they come
            from is read-only).

    ``probe_stack``: a function giving the probe outputs of all points stacked, (z, v, a)
    (k,) each, cut into the groups of ``probes`` by ``probe_slices`` (name -> slice).
    """

    def __init__(self, rail_z: np.ndarray, rail_vz: np.ndarray, probes: dict | None = None,
                 probe_source: Callable[[], dict] | None = None,
                 jacobian: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None,
                 probe_stack: Callable[[], tuple[np.ndarray, ...]] | None = None,
                 probe_slices: dict[str, slice] | None = None) -> None:
        self.rail_z = rail_z
        self.rail_vz = rail_vz
        lazy = probe_source is not None or probe_stack is not None
        self._probes = probes if probes is not None or lazy else {}
        self._probe_source = probe_source
        self._stack_source = probe_stack
        self._stack: tuple[np.ndarray, ...] | None = None
        self._slices = probe_slices
        self.jacobian = jacobian
        """None, or a function giving the step's (d rail_z / d F, d rail_vz / d F) (the
        stepper's affine form of the step, ``MovingLoadTrack(affine=True)``; the same matrices
        as :class:`.compliance.StepCompliance` to round-off)."""

    @property
    def probes(self) -> dict:
        if self._probes is None:
            if self._probe_source is not None:
                self._probes = self._probe_source()
                self._probe_source = None
            else:
                z, v, a = self._stacked()
                assert self._slices is not None
                self._probes = {name: {"z": z[cut], "v": v[cut], "a": a[cut]}
                                for name, cut in self._slices.items()}
        return self._probes

    def _stacked(self) -> tuple[np.ndarray, ...]:
        if self._stack is None:
            assert self._stack_source is not None
            self._stack = self._stack_source()
            self._stack_source = None
        return self._stack

    def probe_stack(self) -> tuple[np.ndarray, ...] | None:
        """(z, v, a) of all probe points stacked (computed on the first call), if the outputs
        were made with ``probe_stack`` and the ``probes`` dict was not made yet (a stepper
        may change its entries: then None, read ``probes``)."""
        if self._probes is not None or (self._stack is None and self._stack_source is None):
            return None
        return self._stacked()

    @property
    def probes_computed(self) -> bool:
        """Whether the probe outputs have been computed (read, or made eagerly)."""
        return self._probes is not None or self._stack is not None


class _PendingTrackState(TrackState):
    """A ``TrackState`` whose modal arrays (q, modal_load, modal_load_rate) are computed when
    first read, by ``compute() -> (q, g, dg/dt, dq/dt)``: a master's pass that is iterated
    again never pays for them (the next step, the probes or a copy read them). The other
    fields are set at once; all arrays are read-only, as for a frozen state."""

    def __init__(self, compute: Callable[[], tuple[np.ndarray, ...]], **known: object) -> None:
        self.__dict__.update(known)
        self._compute: Callable[[], tuple[np.ndarray, ...]] | None = compute
        self._modal: tuple[np.ndarray, ...] | None = None

    def modal(self) -> tuple[np.ndarray, ...]:
        """(q, g, dg/dt, dq/dt), computed on the first call."""
        if self._modal is None:
            assert self._compute is not None
            modal = self._compute()
            for array in modal:
                array.setflags(write=False)
            self._modal, self._compute = modal, None
        return self._modal

    @property
    def q(self) -> np.ndarray:  # type: ignore[override]
        return self.modal()[0]

    @property
    def modal_load(self) -> np.ndarray:  # type: ignore[override]
        return self.modal()[1]

    @property
    def modal_load_rate(self) -> np.ndarray:  # type: ignore[override]
        return self.modal()[2]

    def copy(self) -> TrackState:  # type: ignore[override]
        """A deep copy as a plain ``TrackState`` (new, writeable arrays)."""
        arrays = {f.name: np.array(getattr(self, f.name), copy=True)
                  for f in fields(self) if f.name != "previous_step"}
        return TrackState(**arrays, previous_step=float(self.previous_step))


def _new_state(fields: dict[str, object]) -> TrackState:
    """``TrackState(**fields)`` (every field given) without the keyword packing of the
    dataclass call (issue 15)."""
    state = TrackState.__new__(TrackState)
    state.__dict__.update(fields)
    return state


def _pending_state(compute: Callable[[], tuple[np.ndarray, ...]], known: dict[str, object]
                   ) -> _PendingTrackState:
    """``_PendingTrackState(compute, **known)`` without the keyword packing of a class call
    (a quarter of its cost; issue 15)."""
    state = _PendingTrackState.__new__(_PendingTrackState)
    known["_compute"] = compute
    known["_modal"] = None
    state.__dict__.update(known)
    return state


class _StepPlan:
    """One step of the track (start state, end positions, h) in affine form: the outputs of
    the first pass (end forces ``force``) and the step's Jacobian; for other end forces F the
    outputs are (rail_z, rail_vz) + J (F - force), exact to round-off.

    ``response``: (2P,) rail_z and rail_vz of the first pass (made from them if None);
    ``stacked``: the Jacobian as one (2P, P) matrix if the first pass computed it, else made
    by ``make_jacobian`` when first needed; ``start_force``, ``back``: the start forces and
    the slope of the forces over the step before, (F(t) - F(t - hp)) / hp (None if hp = 0),
    as Python floats (the end force rate of another pass from the same expressions as
    ``MovingLoadTrack.step``'s, on floats: the same numbers)."""

    __slots__ = ("state", "geo", "h", "hp", "speed", "x", "tolerance", "force", "response",
                 "start_force", "back", "_jacobian", "_stacked", "_make_jacobian")

    def __init__(self, state: TrackState, geo: ContactGeometry, h: float, hp: float,
                 speed: np.ndarray, force: np.ndarray, rail_z: np.ndarray,
                 rail_vz: np.ndarray, response: np.ndarray | None, stacked: np.ndarray | None,
                 start_force: list[float], back: list[float] | None,
                 make_jacobian: Callable[[], tuple[np.ndarray, np.ndarray]]) -> None:
        self.state = state
        self.geo = geo
        self.h = h
        self.hp = hp
        self.speed = speed
        self.x = geo.x.tolist()
        # how far another pass's end positions may lie from these and still be this step
        self.tolerance = [SAME_POSITION_ULPS * _ULP * max(abs(b), 1.0) for b in self.x]
        self.force = force
        if response is None:
            response = np.concatenate((_frozen(rail_z), _frozen(rail_vz)))
        self.response = _frozen(response)
        self.start_force = start_force
        self.back = back
        p = force.size
        self._stacked = stacked
        self._jacobian = None if stacked is None else (stacked[:p], stacked[p:])
        self._make_jacobian = make_jacobian

    def jacobian(self) -> tuple[np.ndarray, np.ndarray]:
        """(d rail_z / d F, d rail_vz / d F), read-only, made on first use if not yet."""
        if self._jacobian is None:
            self._jacobian = self._make_jacobian()
        return self._jacobian

    def stacked(self) -> np.ndarray:
        """The Jacobian as one (2P, P) matrix, d (rail_z, rail_vz) / d F."""
        if self._stacked is None:
            self._stacked = _frozen(np.vstack(self.jacobian()))
        return self._stacked


@dataclass(frozen=True)
class ContactGeometry:
    """What depends only on the contact positions x (read-only arrays, shared across calls).

    Attributes (P contacts, m modes, k probe points): x (P,) m; loc: the located points;
    rows, rows_dx: (P, m) complex modal rows of w and dw/dx (unweighted); flex: (P, P)
    residual flexibility G(x_i, x_j), m/N; flex_da, flex_db: (P, P) dG/dx_i and dG/dx_j, 1/N;
    probe_resid, probe_resid_dx: (k, P) residual flexibility from the contacts to the probe
    points and its x-derivative.
    """

    x: np.ndarray
    loc: RailLocation
    rows: np.ndarray
    rows_dx: np.ndarray
    flex: np.ndarray
    flex_da: np.ndarray
    flex_db: np.ndarray
    probe_resid: np.ndarray
    probe_resid_dx: np.ndarray


class MovingLoadTrack:
    """Moving-load stepping on a ``ModalModel``; holds only constant data and caches (no
    state).

    Args:
        model: the reduced modal model.
        probes: name -> indices of the probe points to output, for the probe groups of the
            model ('sleeper', 'ballast_bottom', 'soil_surface'); 'rail' -> positions x (m) of
            rail points.
        reuse: keep the position-dependent work of recent contact positions and compute the
            probe outputs when first read (default: :func:`reuse_default`, True unless
            RAILCOSIM_REUSE=0); False recomputes everything in every call (the previous
            path; same numbers bit for bit).
        compiled: use the numba kernel of the per-mode arithmetic (default: if numba is
            installed and RAILCOSIM_NUMBA is not 0); it agrees with the numpy path to
            round-off (:mod:`railcosim_fmus.track_ground.kernels`).
        affine: use that a step is affine in its end forces (needs ``reuse``; default
            False, the track FMU turns it on). The first call for a start state, end
            positions and h computes the step as without it (the same numbers) and keeps
            its outputs and Jacobian; a further call with other end forces (a master's next
            pass) gives outputs + Jacobian (F - F_first), exact to round-off, and a state
            whose modal arrays are computed only when read (the same numbers as without).
            End positions within :data:`SAME_POSITION_ULPS` ulps of the kept step's count as
            equal (a master's predictor sends them a rounding off the exact ones): the step
            is then that of the kept positions, whose state and Jacobian it gives.
    """

    def __init__(self, model: ModalModel, probes: dict[str, np.ndarray] | None = None,
                 reuse: bool | None = None, compiled: bool | None = None,
                 affine: bool = False) -> None:
        self.model = model
        self.rail = ModalRail(model)
        self.reuse = reuse_default() if reuse is None else bool(reuse)
        self.affine = bool(affine)
        """Affine repeated passes (see the class docstring; only with ``reuse``)."""
        kernel = compiled_modal_step() if compiled is None or compiled else None
        if compiled and kernel is None:
            raise ValueError("compiled = True: numba is not available (or RAILCOSIM_NUMBA=0)")
        self._modal_step = kernel or modal_step_numpy
        self._first_pass = compiled_first_pass() if kernel else None
        self._contact_geometry = compiled_contact_geometry() if kernel else None
        self._modal_state = (compiled_modal_state() if kernel else None) or _modal_state_numpy
        self.compiled = kernel is not None
        """Whether the numba kernel does the per-mode arithmetic of a step."""
        self._step_cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._gain_cache: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}
        self._plans: list[_StepPlan] = []
        self.plan_hits = 0
        """Steps served from a kept affine form (statistics for tests and benchmarks)."""
        self._geometry_cache: dict[bytes, ContactGeometry] = {}
        self._rail_ends = (float(model.rail_x[0]), float(model.rail_x[-1]))
        self._zeros: dict[int, np.ndarray] = {}
        self.geometry_hits = 0
        """Calls served from the geometry cache (statistics for tests and benchmarks)."""
        self.geometry_misses = 0
        """Geometries computed."""
        self.probe_points: dict[str, np.ndarray] = {}
        # all probe points stacked, group by group: weighted modal rows (k, m) and residual
        # flexibility to the rail dofs (k, 2 n_nodes); rail probes are a group like the others
        rows: list[np.ndarray] = []
        residual: list[np.ndarray] = []
        self._probe_slices: dict[str, slice] = {}
        for name, idx in (probes or {}).items():
            if name == "rail":
                loc = self.rail.locate(np.atleast_1d(np.asarray(idx, dtype=float)))
                group_rows = self.rail.rows(loc)
                group_residual = np.einsum("pd,pdr->pr", loc.n, model.rail_residual[loc.dofs])
            else:
                if name not in model.probe_shapes:
                    raise ValueError(f"probe group {name!r} is not in the model (has "
                                     f"{', '.join(model.probe_shapes) or 'none'})")
                idx = np.atleast_1d(np.asarray(idx, dtype=int))
                n_points = model.probe_shapes[name].shape[0]
                if idx.size and (idx.min() < 0 or idx.max() >= n_points):
                    raise ValueError(f"probe {name!r} index out of range 0..{n_points - 1}: "
                                     f"{idx.tolist()}")
                self.probe_points[name] = idx
                group_rows = model.probe_shapes[name][idx]
                group_residual = model.probe_residual[name][idx]
            start = sum(r.shape[0] for r in rows)
            self._probe_slices[name] = slice(start, start + group_rows.shape[0])
            rows.append(group_rows * self.rail.weight)
            residual.append(np.asarray(group_residual, dtype=float))
        m, n_rail = model.n_modes, model.rail_residual.shape[0]
        self._probe_rows = _frozen(np.vstack(rows) if rows else np.zeros((0, m), dtype=complex))
        self._probe_residual = _frozen(np.vstack(residual) if residual
                                       else np.zeros((0, n_rail)))
        if self.compiled:
            # load (or compile) the kernel now, for arrays flagged as in a run (read-only
            # state and rows), so that the first step costs no more than the others
            z = _frozen(np.zeros(m, dtype=complex))
            r = _frozen(np.zeros((1, m), dtype=complex))
            self._modal_step(z, z, z, z, z, z, z, r, r, self.rail.weight,
                             self.rail.eigenvalues, np.zeros(1), 1e-4, 1e-4)
            self._modal_state(z, z, z, z, z, z, z, r, r, self.rail.weight,
                              self.rail.eigenvalues, np.zeros(1), 1e-4, 1e-4)
            geo = self._compiled_geometry(model.rail_x[:1].copy())
            assert self._first_pass is not None
            self._first_pass(z, z, z, z, z, z, z, r, r, self.rail.weight,
                             self.rail.eigenvalues, np.zeros(1), 1e-4, 1e-4, z, z, geo.flex,
                             geo.flex_da, geo.flex_db, np.zeros(1), np.zeros(1), 2)

    @property
    def probe_slices(self) -> dict[str, slice]:
        """Probe group -> its points in the stacked probe outputs
        (``TrackOutputs.probe_stack``)."""
        return dict(self._probe_slices)

    # --- modal load and observation -------------------------------------------------------
    def locate(self, x: np.ndarray) -> RailLocation:
        """The contacts at positions x (m) located on the rail; ValueError naming the contact
        for one off the track."""
        x = np.asarray(x, dtype=float)
        try:
            return self.rail.locate(x, derivatives=False)
        except ValueError:
            for i, xi in enumerate(x):
                try:
                    self.model.rail_point(float(xi))
                except ValueError as err:
                    raise ValueError(f"contact[{i + 1}].x: {err}") from None
            raise

    def geometry(self, x: np.ndarray) -> ContactGeometry:
        """The position-dependent quantities of contacts at x (m): from the cache if these
        exact positions were seen recently (and ``reuse`` is on), else computed. ValueError
        naming the contact for one off the track."""
        x = np.asarray(x, dtype=float)
        if not self.reuse:
            self.geometry_misses += 1
            return self._geometry(x)
        key = x.tobytes()
        found = self._geometry_cache.get(key)
        if found is not None:
            self.geometry_hits += 1
            return found
        self.geometry_misses += 1
        found = self._geometry(x)
        if len(self._geometry_cache) >= _GEOMETRY_CACHE_SIZE:
            self._geometry_cache.pop(next(iter(self._geometry_cache)))  # the oldest
        self._geometry_cache[key] = found
        return found

    def _geometry(self, x: np.ndarray) -> ContactGeometry:
        if self._contact_geometry is not None:
            return self._compiled_geometry(x)
        loc = self.locate(x)
        rail = self.rail
        block = self._probe_residual[:, loc.dofs]  # (k, contacts, 4)
        arrays = (*rail.contact_rows(loc), *rail.contact_residuals(loc),
                  np.einsum("kpd,pd->kp", block, loc.n), np.einsum("kpd,pd->kp", block, loc.dn))
        for array in (*arrays, loc.element, loc.dofs, loc.n, loc.dn, loc.d2n):
            array.flags.writeable = False
        return ContactGeometry(_frozen(np.array(x, copy=True)), loc, *arrays)

    def _compiled_geometry(self, x: np.ndarray) -> ContactGeometry:
        """``_geometry`` by the numba kernel (the same quantities to round-off)."""
        x = np.array(x, dtype=float).ravel()
        model = self.model
        first, last = self._rail_ends
        if not all(first <= xe <= last for xe in x.tolist()):  # NaN fails too
            self.locate(x)  # raises, naming the contact
        assert self._contact_geometry is not None
        element, dofs, n, dn, rows, rows_dx, *arrays = self._contact_geometry(
            model.rail_x, model.rail_phi, self.rail._shapes_real, model.rail_residual,
            self._probe_residual, x)
        loc = RailLocation(element, dofs, n, dn, self._zero_shapes(n.shape[0]))
        rows, rows_dx = rows.view(complex), rows_dx.view(complex)
        for array in (*arrays, rows, rows_dx, element, dofs, n, dn):
            array.setflags(write=False)
        return ContactGeometry(_frozen(x), loc, rows, rows_dx, *arrays)

    def _zero_shapes(self, contacts: int) -> np.ndarray:
        """Read-only zeros (contacts, 4): the d2n of a compiled geometry (not computed)."""
        zeros = self._zeros.get(contacts)
        if zeros is None:
            zeros = self._zeros[contacts] = _frozen(np.zeros((contacts, 4)))
        return zeros

    def modal_load(self, loc: RailLocation, force: np.ndarray,
                   rows: np.ndarray | None = None) -> np.ndarray:
        """g_n = sum_i shape_n(x_i) F_i (Eq. 13 with the load vector N^T F of Eq. 16);
        ``rows``: ``self.rail.rows(loc)`` if already computed."""
        rows = self.rail.rows(loc) if rows is None else rows
        return np.einsum("i,im->m", np.asarray(force, dtype=float), rows)

    def outputs(self, state: TrackState, loc: RailLocation | None = None,
                rows: np.ndarray | None = None) -> TrackOutputs:
        """Outputs for a state (end of the last step). ``loc`` and ``rows`` are accepted for
        compatibility and not needed: the contacts' geometry comes from :meth:`geometry`."""
        return self._outputs(state, self.geometry(state.x))

    def _outputs(self, state: TrackState, geo: ContactGeometry,
                 modal: tuple[np.ndarray, ...] | None = None) -> TrackOutputs:
        """Outputs of ``state`` at contacts ``geo``; ``modal``: (dq/dt, Re rows @ (w q),
        Re rows @ (w dq/dt), Re rows_dx @ (w q)) if the step computed them."""
        lam = self.model.eigenvalues
        if modal is None:
            qdot = lam * state.q + state.modal_load
            w = self.rail.weight
            wq = w * state.q
            wqdot = w * qdot
            modal_z, modal_vz, modal_dz = ((geo.rows @ wq).real, (geo.rows @ wqdot).real,
                                           (geo.rows_dx @ wq).real)
        else:
            qdot, modal_z, modal_vz, modal_dz = modal
        # d/dt G(x_i(t), x_j(t)) = v_i dG/dx_i + v_j dG/dx_j
        flex_rate = (state.speed[:, None] * geo.flex_da + geo.flex_db * state.speed[None, :])
        rail_z = modal_z + geo.flex @ state.force
        rail_vz = (modal_vz + geo.flex @ state.force_rate
                   + flex_rate @ state.force + state.speed * modal_dz)
        qdot.setflags(write=False)
        return self._outputs_of(state, geo, rail_z, rail_vz, lambda: qdot)

    def _outputs_of(self, state: TrackState, geo: ContactGeometry, rail_z: np.ndarray,
                    rail_vz: np.ndarray, modal_rate: Callable[[], np.ndarray]) -> TrackOutputs:
        """The outputs with the rail values given and the probes of ``state`` (when read if
        ``reuse``); ``modal_rate()`` gives dq/dt."""
        if not self._probe_slices:
            return TrackOutputs(rail_z=rail_z, rail_vz=rail_vz)
        out = TrackOutputs(rail_z=rail_z, rail_vz=rail_vz,
                           probe_stack=self._probe_source(state, geo, modal_rate),
                           probe_slices=self._probe_slices)
        if not self.reuse:
            out.probes  # noqa: B018 - computed at once: the previous path
        return out

    def _probe_source(self, state: TrackState, geo: ContactGeometry,
                      modal_rate: Callable[[], np.ndarray]
                      ) -> Callable[[], tuple[np.ndarray, ...]]:
        """The function computing the probe outputs of ``state`` at contacts ``geo``, all
        points stacked, (z, v, a) (:func:`.kernels.probe_outputs_numpy`); ``modal_rate()``
        gives dq/dt."""
        lam, prows = self.model.eigenvalues, self._probe_rows

        def probes() -> tuple[np.ndarray, ...]:
            # residual part of a probe velocity: G dF/dt + (dG/dt following the contacts) F
            qdot = modal_rate()
            return probe_outputs_numpy(prows, state.q, qdot, state.modal_load_rate, lam,
                                       geo.probe_resid, geo.probe_resid_dx, state.force,
                                       state.force_rate, state.speed)

        return probes

    # --- state transitions ---------------------------------------------------------------
    def static_state(self, x: np.ndarray, force: np.ndarray,
                     speed: float | np.ndarray = 0.0) -> TrackState:
        """Static equilibrium under forces at rest at x: dq/dt = 0, q = -g / lambda.

        ``speed`` (m/s): the contacts' speed recorded in the state (used only for rail_vz
        before the first step); the state is read-only (:meth:`TrackState.freeze`)."""
        x = np.asarray(x, dtype=float).copy()
        force = np.asarray(force, dtype=float).copy()
        g = self.modal_load(self.locate(x), force, self.geometry(x).rows)
        q = -g / self.model.eigenvalues
        zeros_c = np.zeros_like(x)
        return TrackState(q=q, x=x, force=force, modal_load=g, force_rate=zeros_c.copy(),
                          speed=np.broadcast_to(np.asarray(speed, dtype=float), x.shape).copy(),
                          modal_load_rate=np.zeros_like(g), previous_load=g.copy(),
                          previous_force=force.copy(), previous_step=0.0).freeze()

    def _coefficients(self, h: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        c = self._step_cache.get(h)
        if c is None:
            if len(self._step_cache) > 64:
                self._step_cache.clear()
            E, c0, c1 = exponential_step_coefficients(self.model.eigenvalues, h)
            c = (E, c0, c1, quadratic_step_coefficient(self.model.eigenvalues, h))
            for array in c:
                array.flags.writeable = False
            self._step_cache[h] = c
        return c

    def gains(self, h: float, hp: float) -> tuple[np.ndarray, np.ndarray]:
        """(w k, w (lambda k + 1)) per mode for a step h after a step hp (0: after statics),
        k = d q(t + h) / d g(t + h) = c1 + c2 / (h (h + hp)) (c1 for hp = 0): the modal gains
        of the step's Jacobian (:mod:`.compliance`); read-only, cached."""
        key = (h, hp)
        gains = self._gain_cache.get(key)
        if gains is None:
            if len(self._gain_cache) > 64:
                self._gain_cache.clear()
            lam = self.model.eigenvalues
            _, _, c1, c2 = self._coefficients(h)
            k = np.array(c1, dtype=complex)
            if hp > 0:
                k = k + c2 / (h * (h + hp))
            w = self.rail.weight
            gains = (_frozen(w * k), _frozen(w * (lam * k + 1.0)))
            self._gain_cache[key] = gains
        return gains

    def _jacobian(self, geo: ContactGeometry, speed: np.ndarray, h: float, hp: float,
                  modal: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """The step's (d rail_z / d F, d rail_vz / d F), read-only; ``modal``: its modal parts
        if the step's kernel computed them (else BLAS)."""
        if modal is None:
            modal = modal_jacobian_numpy(geo.rows, geo.rows_dx, *self.gains(h, hp))
        d_z, d_vz = assemble_compliance(modal, geo.flex, geo.flex_da, geo.flex_db, speed, h, hp)
        return _frozen(d_z), _frozen(d_vz)

    def _find_plan(self, state: TrackState, x_end: np.ndarray, h: float) -> _StepPlan | None:
        """A kept step from ``state`` over h to positions equal to x_end (within
        :data:`SAME_POSITION_ULPS` ulps), or None."""
        if not self._plans:
            return None
        x = x_end.tolist()
        for plan in reversed(self._plans):
            if plan.state is not state or plan.h != h or len(plan.x) != len(x):
                continue
            for a, b, tolerance in zip(x, plan.x, plan.tolerance, strict=True):
                if abs(a - b) > tolerance:
                    break
            else:
                return plan
        return None

    def step(self, state: TrackState, x_end: np.ndarray, force_end: np.ndarray, h: float
             ) -> tuple[TrackState, TrackOutputs]:
        """Advance ``state`` by h with contacts moving linearly to ``x_end`` under forces
        varying linearly to ``force_end``. Returns (new state, outputs at the end); the new
        state is read-only and ``state`` is not changed.

        Raises ValueError (naming the contact and position) for a contact outside the track,
        and for a non-positive or non-finite step.
        """
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"step size h = {h!r} s: must be a finite positive number")
        x_end = np.asarray(x_end, dtype=float)
        force_end = np.asarray(force_end, dtype=float)
        forces = force_end.tolist()
        if not all(map(math.isfinite, forces)):
            raise ValueError(f"contact forces must be finite, got {forces}")
        h = float(h)
        affine = self.affine and self.reuse
        if affine:
            plan = self._find_plan(state, x_end, h)
            if plan is not None:
                self.plan_hits += 1
                return self._repeat(plan, force_end)
        geo = self.geometry(x_end)
        E, c0, c1, c2 = self._coefficients(h)
        hp = float(state.previous_step)
        # the end force rate, slope + curvature h, and the speeds on floats (the same
        # operations as on arrays, element by element: the same bits; issue 15)
        start = state.force.tolist()
        slopes = [(f - f0) / h for f, f0 in zip(forces, start, strict=True)]
        back = None
        if hp > 0:
            hh = h + hp
            back = [(f0 - fb) / hp for f0, fb in zip(start, state.previous_force.tolist(),
                                                      strict=True)]
            rates = [s + (s - b) / hh * h for s, b in zip(slopes, back, strict=True)]
        else:
            rates = [s + 0.0 for s in slopes]  # + zero curvature (-0.0 becomes +0.0)
        speeds = [(xe - x0) / h for xe, x0 in zip(x_end.ravel().tolist(), state.x.tolist(),
                                                  strict=True)]
        # rows of one new array: writeable floats, as the kernels' signature has them
        force, force_rate, speed = np.array((forces, rates, speeds))
        # the modal load quadratic through (t0 - hp, t0, t0 + h) (linear if hp = 0) and the
        # exact update of q for it, per mode (kernels.modal_step_numpy)
        args = (E, c0, c1, c2, state.q, state.modal_load, state.previous_load, geo.rows,
                geo.rows_dx, self.rail.weight, self.rail.eigenvalues, force, h, hp)
        response: np.ndarray | None = None
        stacked: np.ndarray | None = None
        if self._first_pass is not None:
            # one call: the step, its rail outputs and (with the affine form, for a few
            # contacts) its Jacobian (kernels_numba.first_pass)
            fused = affine and force.size <= _FUSED_JACOBIAN_CONTACTS
            q, g_end, load_rate, qdot, response, stacked = self._first_pass(
                *args, *self.gains(h, hp), geo.flex, geo.flex_da, geo.flex_db, speed,
                force_rate, 2 if fused else 1)
            stacked = stacked if fused else None
            modal = None
        else:
            q, g_end, load_rate, qdot, *sums = self._modal_step(*args)
            modal = (qdot, *sums)
        new = _new_state({"q": q, "x": geo.x, "force": force, "modal_load": g_end,
                          "force_rate": force_rate, "speed": speed,
                          "modal_load_rate": load_rate,
                          "previous_load": _shared(state.modal_load),
                          "previous_force": _shared(state.force), "previous_step": h,
                          "support_force": _EMPTY, "support_force_rate": _EMPTY,
                          "previous_support_force": _EMPTY})
        # read-only like TrackState.freeze(): the others are shared read-only arrays already
        for array in (q, g_end, load_rate, force, force_rate, speed):
            array.setflags(write=False)
        if modal is None:
            assert response is not None
            p = force.size
            qdot.setflags(write=False)
            response.setflags(write=False)
            if stacked is not None:
                stacked.setflags(write=False)
            out = self._outputs_of(new, geo, response[:p], response[p:], lambda: qdot)
        else:
            out = self._outputs(new, geo, modal)
        if affine:
            plan = _StepPlan(state, geo, h, hp, speed, force, out.rail_z, out.rail_vz,
                             response, stacked, start, back,
                             lambda: self._jacobian(geo, speed, h, hp))
            if len(self._plans) >= _PLAN_CACHE_SIZE:
                del self._plans[0]
            self._plans.append(plan)
            out.jacobian = plan.jacobian
        return new, out

    def _repeat(self, plan: _StepPlan, force_end: np.ndarray) -> tuple[TrackState, TrackOutputs]:
        """The step of ``plan`` with end forces ``force_end``: outputs from its affine form,
        the state's modal arrays when read."""
        state, geo, h, hp = plan.state, plan.geo, plan.h, plan.hp
        response = plan.response + plan.stacked() @ (force_end - plan.force)
        p = force_end.size
        rail_z, rail_vz = response[:p], response[p:]
        forces = force_end.tolist()
        start = plan.start_force
        # the end force rate as in step(): slope + curvature h, on floats (the same
        # operations in the same order)
        if plan.back is not None:
            hh = h + hp
            rates = [(s := (f - f0) / h) + (s - b) / hh * h
                     for f, f0, b in zip(forces, start, plan.back, strict=True)]
        else:
            rates = [(f - f0) / h + 0.0 for f, f0 in zip(forces, start, strict=True)]
        # both as rows of one read-only array (views of a read-only array are read-only)
        force, force_rate = _frozen(np.array((forces, rates)))
        step = self._modal_state
        coefficients = self._coefficients(h)
        w, lam = self.rail.weight, self.rail.eigenvalues

        def modal() -> tuple[np.ndarray, ...]:
            return step(*coefficients, state.q, state.modal_load, state.previous_load,
                        geo.rows, geo.rows_dx, w, lam, force, h, hp)

        new = _pending_state(modal, {
            "x": geo.x, "force": force, "force_rate": force_rate, "speed": plan.speed,
            "previous_load": _shared(state.modal_load), "previous_force": _shared(state.force),
            "previous_step": h, "support_force": _EMPTY, "support_force_rate": _EMPTY,
            "previous_support_force": _EMPTY})
        out = self._outputs_of(new, geo, rail_z, rail_vz, lambda: new.modal()[3])
        out.jacobian = plan.jacobian
        return new, out

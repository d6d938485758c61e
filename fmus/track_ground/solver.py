"""How the track FMU steps the track-ground model in time: the user's choice of method.

Three methods, chosen by the FMU parameter ``solver.method`` (:class:`SolverParameters`):

* ``modal`` (default): the seed paper's complex modal superposition (Eqs. 13-21): the FE model
  is reduced once to complex modes (:mod:`.modal`, stored in the on-disk cache of
  :mod:`.cache`) and each step is exact per mode (:mod:`.dynamics`). The reduction costs about
  m^3 in the number of modes m, so long tracks are out of its reach (issue 14).
* ``direct``: the unreduced FE model integrated in time (:mod:`.direct`, ``DirectTrack``): no
  reduction, no cache, no reduction error; one sparse factorisation per step size.
* ``segments``: the soil reduced by segmented Craig-Bampton (:mod:`.segments`,
  ``reduce_segments``), then the smaller FE system integrated in time as for ``direct``.

:class:`MethodParameters` gathers the method and the settings of the two time-domain methods;
its fields become the FMU parameters ``solver.method``, ``direct.<field>`` and
``segments.<field>`` (:mod:`.fmu_parameters`). None of them enters the modal cache key: for
``modal`` the model, its cache file and its results are those of before.

:func:`prepare` does the expensive part of a method once (load or reduce the modal model;
assemble, and for ``segments`` reduce, the FE system) and returns a :class:`PreparedTrack`,
which builds the stepper for the probes asked for and names what the FMU steps
(``mode_count``, ``dof_count``). Pure numpy/scipy; no FMI.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..common.errors import ParameterError
from ..common.schema import param
from .assembly import TrackSystem, assemble
from .cache import cache_dir, cache_key, load_or_reduce
from .compliance import StepCompliance
from .direct import DirectSettings, DirectTrack
from .modal import ModalModel, ModalParameters
from .parameters import TrackParameters
from .segments import SegmentSettings, reduce_segments
from .supports import SupportedTrack, track_with_supports

__all__ = ["METHODS", "MethodParameters", "PreparedTrack", "SolverParameters",
           "load_modal_model", "prepare"]

METHODS: tuple[str, ...] = ("modal", "direct", "segments")
"""The values of ``solver.method``."""


@dataclass(frozen=True)
class SolverParameters:
    """The time-stepping method of the track FMU.

    Attributes:
        method: 'modal' (complex modal superposition of the seed paper, reduced once and
            cached), 'direct' (the unreduced FE model integrated in time) or 'segments' (the
            soil reduced by segments, then integrated in time).
    """

    method: str = param("modal", unit=None,
                        doc="Time stepping of the track-ground model: 'modal' (complex "
                            "modes, reduced once and cached), 'direct' (the FE model "
                            "integrated in time, no reduction) or 'segments' (soil reduced "
                            "by segments, then integrated in time)",
                        source="modal: the seed paper's Eqs. 13-21; docs/track_fmu.md, "
                               "Methods", choices=METHODS)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ParameterError(f"solver.method = {self.method!r}: must be one of "
                                 f"{', '.join(METHODS)}")


@dataclass(frozen=True)
class MethodParameters:
    """The method and the settings of the two time-domain methods (FMU parameters
    ``solver.*``, ``direct.*``, ``segments.*``). The settings of a method not chosen are
    validated and otherwise ignored."""

    solver: SolverParameters = param(default_factory=SolverParameters, unit=None,
                                     doc="The time-stepping method")
    direct: DirectSettings = param(default_factory=DirectSettings, unit=None,
                                   doc="Time integration of 'direct' and 'segments'")
    segments: SegmentSettings = param(default_factory=SegmentSettings, unit=None,
                                      doc="Soil reduction of 'segments'")

    @property
    def method(self) -> str:
        return self.solver.method


def load_modal_model(params: TrackParameters, modal: ModalParameters,
                     directory: str | Path | None = None,
                     log: Callable[[str], None] | None = None) -> ModalModel:
    """The modal model from the cache, reduced and stored first if it is not there.

    ``directory``: cache folder ('' or None: :func:`railcosim_fmus.track_ground.cache.cache_dir`).
    ``log`` receives one line saying where the model came from and how long it took.
    """
    folder = Path(directory) if directory else cache_dir()
    started = time.perf_counter()
    model, cached = load_or_reduce(params, modal, directory=folder, log=log)
    if log is not None:
        seconds = time.perf_counter() - started
        where = folder / f"{cache_key(params, modal)}.npz"
        action = "loaded from" if cached else "reduced and stored in"
        log(f"modal track-ground model ({params.mesh.bays} bays, {model.n_modes} modes) "
            f"{action} {where} in {seconds:.1f} s")
    return model


Compliance = Callable[[np.ndarray, np.ndarray, float, float], tuple[np.ndarray, np.ndarray]]
"""(x, speed, h, hp) -> (d rail_z / d F, d rail_vz / d F), as ``StepCompliance.matrices``."""


class PreparedTrack(Protocol):
    """What :func:`prepare` made for one method (constant after initialisation)."""

    @property
    def method(self) -> str: ...

    @property
    def summary(self) -> str:
        """What was prepared and what it cost (the FMU logs it)."""

    @property
    def mode_count(self) -> int:
        """Complex modal coordinates (conjugate pairs once); 0 for the time-domain methods."""

    @property
    def dof_count(self) -> int:
        """Coordinates stepped in time: the complex modes for 'modal', the FE system's dofs
        for 'direct' and 'segments'."""

    @property
    def soil_surface_x(self) -> np.ndarray | None:
        """x of the soil-surface points the probes interpolate between (m); None: no soil."""

    def stepper(self, probes: dict[str, np.ndarray], params: TrackParameters,
                reuse: bool) -> Any:
        """The time stepper (``static_state``, ``outputs``, ``step``) for these probes."""

    def compliance(self, stepper: Any) -> Compliance:
        """The step compliance of a stepper made by :meth:`stepper`."""


@dataclass(frozen=True)
class ModalPrepared:
    """The modal model (method 'modal')."""

    model: ModalModel
    summary: str = ""
    method: str = "modal"

    @property
    def mode_count(self) -> int:
        return self.model.n_modes

    @property
    def dof_count(self) -> int:
        return self.model.n_modes

    @property
    def soil_surface_x(self) -> np.ndarray | None:
        return self.model.probe_x.get("soil_surface")

    def stepper(self, probes: dict[str, np.ndarray], params: TrackParameters,
                reuse: bool) -> Any:
        return track_with_supports(self.model, probes, params, reuse)

    def compliance(self, stepper: Any) -> Compliance:
        # with hanging sleepers: the compliance of the track without their unilateral
        # supports (a prior for the master's Newton update, which it drops for the rest of a
        # step when it does not reduce the residual)
        track = stepper.base if isinstance(stepper, SupportedTrack) else stepper
        return StepCompliance(track).matrices


@dataclass(frozen=True)
class TimeDomainPrepared:
    """The FE system integrated in time (methods 'direct' and 'segments')."""

    system: TrackSystem
    settings: DirectSettings
    method: str
    summary: str = ""

    @property
    def mode_count(self) -> int:
        return 0

    @property
    def dof_count(self) -> int:
        return int(self.system.n_dofs)

    @property
    def soil_surface_x(self) -> np.ndarray | None:
        x, _ = self.system.soil_surface()
        return x if x.size else None

    def stepper(self, probes: dict[str, np.ndarray], params: TrackParameters,
                reuse: bool) -> Any:
        return DirectTrack(self.system, probes, self.settings, reuse=reuse)

    def compliance(self, stepper: Any) -> Compliance:
        return stepper.compliance


def prepare(choice: MethodParameters, params: TrackParameters, modal: ModalParameters,
            cache_directory: str | Path | None = None,
            log: Callable[[str], None] | None = None) -> PreparedTrack:
    """The expensive part of the chosen method, done once: the modal model loaded from the
    cache or reduced and stored ('modal'; ``modal`` and ``cache_directory`` apply), or the FE
    system assembled ('direct') and its soil reduced by segments ('segments'; no cache file
    is read or written). ``log`` receives the cache's messages (a damaged file replaced);
    the prepared track's ``summary`` says what was done and what it cost."""
    method = choice.method
    started, wall = time.process_time(), time.perf_counter()

    def cost() -> str:
        return (f"{time.perf_counter() - wall:.1f} s ({time.process_time() - started:.1f} s "
                "CPU)")

    if method == "modal":
        lines: list[str] = []
        model = load_modal_model(params, modal, cache_directory, lines.append)
        if log is not None:
            for line in lines[:-1]:  # a damaged cache file replaced
                log(line)
        return ModalPrepared(model, f"solver.method = modal: {lines[-1]}")
    system = assemble(params)
    full = system.n_dofs
    if method == "segments":
        system = reduce_segments(system, choice.segments)
        what = (f"FE model of {params.mesh.bays} bays assembled ({full} dofs) and its soil "
                f"reduced by segments to {system.n_dofs} dofs")
    else:
        what = f"FE model of {params.mesh.bays} bays assembled ({full} dofs, no reduction)"
    return TimeDomainPrepared(system, choice.direct, method,
                              f"solver.method = {method}: {what} in {cost()}; integrated in "
                              "time, no modal cache" + _mesh_note(params))


MESH_CHECK_ELEMENTS = 6.0
"""Soil elements per shear wavelength below which the time-domain methods' log line says the
soil mesh under-resolves a layer (about 6 for bilinear quads, Kuhlemeyer & Lysmer 1973)."""


def _mesh_note(params: TrackParameters) -> str:
    """'' or a note that the soil mesh resolves some layer's shear waves with fewer than
    MESH_CHECK_ELEMENTS elements per wavelength at ``mesh.soil_mesh_frequency``, and how to
    size it from the layers (``mesh.soil_elements_per_wavelength``). The time-domain methods
    have no reduction error, so the mesh is their accuracy limit in the soil; it is not
    refined by default (it would double the stiff track's dofs and multiply the soft one's by
    ten, docs/track_fmu.md "Methods")."""
    mesh, subsoil = params.mesh, params.subsoil
    if not subsoil.enabled or mesh.soil_elements_per_wavelength > 0:
        return ""
    f = mesh.soil_mesh_frequency
    counts = mesh.elements_per_wavelength(subsoil.layers, params.sleeper.spacing, f)
    coarse = [f"layer {i} ({layer.shear_wave_speed:.0f} m/s: {n:.1f})"
              for i, (layer, n) in enumerate(zip(subsoil.layers, counts, strict=True))
              if n < MESH_CHECK_ELEMENTS]
    if not coarse:
        return ""
    return (f"; note: the soil mesh has fewer than {MESH_CHECK_ELEMENTS:g} elements per shear "
            f"wavelength at {f:g} Hz in {', '.join(coarse)}: set "
            f"mesh.soil_elements_per_wavelength = {MESH_CHECK_ELEMENTS:g} to size it from the "
            "layers")

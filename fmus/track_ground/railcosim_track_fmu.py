"""pythonfmu script of the railcosim track-ground FMU (FMI 2.0 co-simulation).

Thin adapter: every variable and every FMI call is forwarded to
:class:`fmus.track_ground.fmu_core.TrackFmuCore`. The module name is unique
(``railcosim_track_fmu``) because pythonfmu imports each FMU script as a top-level module and
two FMUs whose scripts share a name cannot live in one process.

Imports: pythonfmu puts the FMU's ``resources`` folder first on ``sys.path`` before importing
this module. The build packs the physics as ``resources/fmus/track_ground`` (``fmus`` is a
namespace package, so the ``fmus`` folders of several project FMUs merge). All imports are done
here at import time, so the FMU keeps working if its extracted folder is removed later.

Resources: ``railcosim_track.json`` fixes the number of contacts at build time
(``{"contact_count": 2}``; 2 if the file is absent) and ``irregularity_default.csv`` is the
profile used for ``irregularity = 'default'``.

Discard: a step that cannot be completed is logged with its reason (category
logStatusDiscard) and returns fmi2Discard with the state left at the start of the step; the
master restores a saved state or repeats the step with other inputs. pythonfmu 0.7's C layer
then reports fmi2GetBooleanStatus(fmi2Terminated) = true for the rest of the instance's life,
which the master must ignore for this FMU.

No exception may leave a callback (pythonfmu 0.7 answers one with fmi2Fatal and deletes the
Python instance): every callback catches its errors and logs them (logStatusError). A rejected
set (e.g. a fixed parameter after initialisation) is ignored, an unreadable output reads NaN,
failed initialisation leaves the FMU uninitialised and every later fmi2DoStep returns
fmi2Discard with the reason.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from fmus.track_ground.fmu_core import DEFAULT_CONTACT_COUNT, TrackFmuCore

CONFIG_FILE = "railcosim_track.json"
DEFAULT_PROFILE_FILE = "irregularity_default.csv"
MODEL_NAME = "railcosim_track"

_TYPES = {"Real": Real, "Integer": Integer, "String": String}
_NOT_READABLE = {"Real": math.nan, "Integer": 0, "String": ""}


def _read_contact_count(resources: str | None) -> int:
    if resources:
        config = Path(resources) / CONFIG_FILE
        if config.is_file():
            return int(json.loads(config.read_text())["contact_count"])
    return DEFAULT_CONTACT_COUNT


class RailcosimTrack(Fmi2Slave):
    author = "railcosim"
    description = (
        "Modal track-ground model (rail, pads, sleepers, ballast, layered subsoil) under moving "
        "wheel loads, with rail irregularity; z downward, SI units, force positive in "
        "compression"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = MODEL_NAME
        profile = Path(self.resources) / DEFAULT_PROFILE_FILE if self.resources else None
        self.core = TrackFmuCore(_read_contact_count(self.resources), default_profile=profile,
                                 log=self._info)
        # Read by railcosim.build.fmubuild to write units into modelDescription.xml.
        self.variable_units: dict[str, str] = {}
        for spec, getter, setter in self.core.variables():
            self.register_variable(
                _TYPES[spec.type](
                    spec.name,
                    causality=Fmi2Causality[spec.causality],
                    variability=Fmi2Variability[spec.variability],
                    description=spec.description,
                    getter=self._guarded_getter(spec.name, spec.type, getter),
                    setter=None if setter is None else self._guarded_setter(spec.name, setter),
                )
            )
            if spec.unit is not None:
                self.variable_units[spec.name] = spec.unit

    def _log(self, message: str, status: Fmi2Status) -> None:
        # The FMI logger takes a printf-style format string: escape '%' in our text.
        self.log(message.replace("%", "%%"), status)

    def _info(self, message: str) -> None:
        self._log(message, Fmi2Status.ok)

    def _error(self, message: str) -> None:
        self._log(message, Fmi2Status.error)

    def _guarded_getter(self, name, kind, getter):
        def get():
            try:
                return getter()
            except Exception as error:  # see module docstring: never raise into pythonfmu
                self._error(f"reading {name} failed, {_NOT_READABLE[kind]!r} returned: {error}")
                return _NOT_READABLE[kind]

        return get

    def _guarded_setter(self, name, setter):
        def set_value(value):
            try:
                setter(value)
            except Exception as error:  # see module docstring: never raise into pythonfmu
                self._error(f"setting {name} = {value!r} ignored: {error}")

        return set_value

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        try:
            self.core.setup_experiment(start_time)
        except Exception as error:
            self._error(f"setup_experiment failed: {error}")

    def exit_initialization_mode(self):
        try:
            reason = self.core.exit_initialisation()
        except Exception as error:
            reason = f"initialisation failed: {error}"
        if reason is not None:
            self._error(reason)

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            reason = self.core.do_step(current_time, step_size)
        except Exception as error:
            reason = f"step from t = {current_time!r} s failed unexpectedly: {error!r}"
        if reason is None:
            return True
        self._log(reason, Fmi2Status.discard)
        return False

    def _get_fmu_state(self):
        try:
            return self.core.snapshot()
        except Exception as error:
            self._error(f"saving the FMU state failed: {error}")
            return None

    def _set_fmu_state(self, state):
        try:
            self.core.restore(state)
        except Exception as error:
            self._error(f"restoring the FMU state failed, state unchanged: {error}")

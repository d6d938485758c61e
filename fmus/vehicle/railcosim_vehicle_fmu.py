"""pythonfmu script of the railcosim vehicle FMU (FMI 2.0 co-simulation).

Thin adapter: every variable and every FMI call is forwarded to
:class:`fmus.vehicle.fmu_core.VehicleFmuCore`. The module name is unique
(``railcosim_vehicle_fmu``) because pythonfmu imports each FMU script as a top-level module and
two FMUs whose scripts share a name cannot live in one process.

Imports: pythonfmu puts the FMU's ``resources`` folder first on ``sys.path`` before importing
this module. The build packs the physics as ``resources/fmus/vehicle``; ``fmus`` is a namespace
package, so ``fmus.vehicle`` is found either there or in an installed railcosim, and the
``fmus`` folders of several project FMUs merge. All imports are done here at import time
(nothing lazily later), so the FMU keeps working if its extracted folder is removed.

The number of wheels is fixed at build time by ``railcosim_vehicle.json`` in the resources
(``{"wheelset_count": 2}``; 2 if the file is absent).

Discard: a step that cannot be completed is logged with its reason (category
logStatusDiscard) and returns fmi2Discard with the state left at the start of the step.
pythonfmu 0.7's C layer then reports fmi2GetBooleanStatus(fmi2Terminated) = true for the rest
of the instance's life; that flag does not stop the FMU: the master restores a saved state
(fmi2SetFMUstate) or simply repeats the step with corrected inputs or a shorter step, and must
ignore fmi2Terminated of this FMU.

No exception may leave a callback: pythonfmu 0.7 answers any Python exception with fmi2Fatal
and deletes the Python instance, after which the next call on the instance crashes the host
process. Every callback here therefore catches its errors and logs them (category
logStatusError): a rejected fmi2SetReal (e.g. a fixed parameter after initialisation) is
ignored, an unreadable variable reads NaN, failed initialisation leaves the FMU uninitialised
and every later fmi2DoStep returns fmi2Discard with the reason.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from fmus.vehicle.fmu_core import VehicleFmuCore

CONFIG_FILE = "railcosim_vehicle.json"
MODEL_NAME = "railcosim_vehicle"


def _read_wheelset_count(resources: str | None) -> int:
    if resources:
        config = Path(resources) / CONFIG_FILE
        if config.is_file():
            return int(json.loads(config.read_text())["wheelset_count"])
    return 2


class RailcosimVehicle(Fmi2Slave):
    author = "railcosim"
    description = (
        "X2000 bogie on one rail with Hertzian wheel-rail contact (vertical dynamics); "
        "z downward, SI units, contact force positive in compression"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = MODEL_NAME
        self.core = VehicleFmuCore(_read_wheelset_count(self.resources))
        # Read by railcosim.build.fmubuild to write units into modelDescription.xml.
        self.variable_units: dict[str, str] = {}
        for spec, getter, setter in self.core.variables():
            variable_type = Integer if spec.type == "Integer" else Real
            self.register_variable(
                variable_type(
                    spec.name,
                    causality=Fmi2Causality[spec.causality],
                    variability=Fmi2Variability[spec.variability],
                    description=spec.description,
                    getter=self._guarded_getter(spec.name, getter),
                    setter=None if setter is None else self._guarded_setter(spec.name, setter),
                )
            )
            if spec.unit is not None:
                self.variable_units[spec.name] = spec.unit

    def _log(self, message: str, status: Fmi2Status) -> None:
        # The FMI logger takes a printf-style format string: escape '%' in our text.
        self.log(message.replace("%", "%%"), status)

    def _error(self, message: str) -> None:
        self._log(message, Fmi2Status.error)

    def _guarded_getter(self, name, getter):
        def get():
            try:
                return getter()
            except Exception as error:  # see module docstring: never raise into pythonfmu
                self._error(f"reading {name} failed, NaN returned: {error}")
                return math.nan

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

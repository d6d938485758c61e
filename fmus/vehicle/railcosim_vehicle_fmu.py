"""pythonfmu script of the railcosim vehicle FMU (FMI 2.0 co-simulation).

Thin adapter: every variable and every FMI call is forwarded to
:class:`railcosim_fmus.vehicle.fmu_core.VehicleFmuCore`. The module name is unique
(``railcosim_vehicle_fmu``) because pythonfmu imports each FMU script as a top-level module and two
FMUs whose scripts share a name cannot live in one process.

Imports: pythonfmu puts the FMU's ``resources`` folder first on ``sys.path`` before importing
this module. The build packs the physics as ``resources/railcosim_fmus/vehicle``;
``railcosim_fmus`` is a namespace package, so ``railcosim_fmus.vehicle`` is found either there
or in an installed railcosim, and the ``railcosim_fmus`` folders of several project FMUs merge.
All imports are done here at import time (nothing lazily later), so the FMU keeps working if its
extracted folder is removed.

The number of wheels is fixed at build time by ``railcosim_vehicle.json`` in the resources
(``{"wheelset_count": 2}``; 2 if the file is absent).

The FMI glue (state machine, guarded getters and setters, discard, state save/restore, what status
a host sees) is the shared adapter :mod:`railcosim_fmus.fmi_adapter.glue`, packed into the FMU
under a versioned name by ``railcosim.build.fmubuild``.
"""

from __future__ import annotations

import json
from pathlib import Path

from pythonfmu import Fmi2Slave
from railcosim_fmus.fmi_adapter import glue as adapter
from railcosim_fmus.vehicle.fmu_core import VehicleFmuCore

CONFIG_FILE = "railcosim_vehicle.json"
MODEL_NAME = "railcosim_vehicle"


def _read_wheelset_count(resources: str | None) -> int:
    if resources:
        config = Path(resources) / CONFIG_FILE
        if config.is_file():
            return int(json.loads(config.read_text())["wheelset_count"])
    return 2


@adapter.fmi_callbacks
class RailcosimVehicle(Fmi2Slave):  # literal: pythonfmu's C layer finds the class by this line
    author = "railcosim"
    description = (
        "X2000 bogie on one rail with Hertzian wheel-rail contact (vertical dynamics); "
        "z downward, SI units, contact force positive in compression"
    )
    do_step = adapter.do_step  # exception -> logged reason + fmi2Discard

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = MODEL_NAME
        adapter.attach(self, VehicleFmuCore(_read_wheelset_count(self.resources)))

"""Vehicle subsystem: the X2000 bogie on one rail with Hertzian wheel-rail contact.

Pure physics (numpy/scipy, no FMI): :mod:`.parameters` (Table 1 and sourced additions),
:mod:`.contact` (Eq. 2: the wheel-rail compression, the Hertz law and its tangent, C_H; also
used by the reference solvers), :mod:`.model` (Eq. 1, static equilibrium, time step),
:mod:`.fmu_core` (FMI-independent runtime behind the FMU). The pythonfmu script is
``railcosim_vehicle_fmu.py`` in this folder; build it with ``railcosim build vehicle``.
"""

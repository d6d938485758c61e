"""Vehicle subsystem: the X2000 bogie, or a whole X2000 car, on one rail with Hertzian contact.

Pure physics (numpy/scipy, no FMI): :mod:`.parameters` (Table 1 and sourced additions),
:mod:`.contact` (Eq. 2: the wheel-rail compression, the Hertz law and its tangent, C_H; also
used by the reference solvers), :mod:`.model` (Eq. 1, static equilibrium, time step),
:mod:`.stepper` (the time step in one call: numba kernels of :mod:`.kernels_numba` or pure
Python), :mod:`.jacobian` (its step Jacobian), :mod:`.car` (carbody bounce and pitch on two
bogies through secondary suspensions, X2000 power and trailer cars), :mod:`.fmu_core`
(FMI-independent runtime behind the FMUs, with its bogie variant) and :mod:`.car_fmu_core`
(its car variant). The pythonfmu scripts are
``railcosim_vehicle_fmu.py`` and ``railcosim_car_fmu.py`` in this folder; build them with
``railcosim build vehicle`` and ``railcosim build car``.
"""

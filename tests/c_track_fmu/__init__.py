"""A track-like FMU written in C that holds its inputs over the step (swap test, issue 12).

`rail_support.c` is the model and its FMI calls (the shared ones are in
tests/c_vehicle_fmu/fmi2_common.h), `modelDescription.xml.in` the description template,
`build.build_c_track_fmu` compiles both into an .fmu.
"""

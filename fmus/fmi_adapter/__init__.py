"""The project's one FMI adapter, shared by every pythonfmu script (see :mod:`.glue`).

:mod:`.glue` holds the FMI 2.0 callbacks and state machine; :mod:`.spec` the variable
description and time tolerance that the FMI-free cores use. ``railcosim.build.fmubuild`` packs this
package into each FMU as ``railcosim_fmus.fmi_adapter_<fingerprint>`` (a hash of its source), so
that two FMUs built from different versions of it run their own copy in one process.
"""

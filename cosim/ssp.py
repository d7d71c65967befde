"""Import and export systems as SSP 1.0 (``.ssp`` archives or bare ``.ssd`` files).

* `export_ssp` (`cosim.ssp_export`) writes an archive that libcosim
  (``CosimExecution.from_ssp_file``), ecos (``EcosSimulation(ssp_path=...)``, then
  ``init(parameter_set="start-values")``), fmpy (``fmpy.ssp.simulate_ssp``) and our master run:
  typed connectors with units, the start values as one system-level ``.ssv`` and inline per
  component, the controller signals either as the system's connectors (default) or left out
  (``open_loop=True``, for tools without a controller);
* `load_ssp` (`cosim.ssp_import`) reads ours and other tools' files: nested systems (flattened),
  ``.ssv`` parameter sets, ``.ssm`` parameter mappings, binding prefixes, units from ``ssc:Unit``;
  what stays unsupported (signal dictionaries, TLM, connection transformations) is refused with one
  line naming the element.

A system loaded from an exported SSP runs bit-identically to the original (tested), and a round
trip keeps every start value and connection. The coupling delays of the other tools, and how the
tests account for them, are in ``docs/systems.md`` ("Other formats").
"""

from __future__ import annotations

from cosim.ssp_common import ANNOTATION_TYPE, FMU_TYPE, NS, PARAMETER_SET_NAME
from cosim.ssp_export import export_ssp, system_to_ssd
from cosim.ssp_import import load_ssp, ssd_to_system

__all__ = ["export_ssp", "load_ssp", "system_to_ssd", "ssd_to_system", "NS", "ANNOTATION_TYPE", "FMU_TYPE",
           "PARAMETER_SET_NAME"]

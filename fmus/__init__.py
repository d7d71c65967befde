"""The FMUs of flexlink-cosim: C sources, variable tables, build, and lookup of built FMUs.

>>> import fmus
>>> fmus.available()                      # doctest: +SKIP
['Encoder', 'FlexLink1DOF', 'FlexLink2DOF', 'MotorAmplifier', 'Passthrough', 'StrainGauge']
>>> fmus.path("FlexLink2DOF", fmi=3)      # doctest: +SKIP
PosixPath('/root/.cache/flexlink-cosim/fmus/3c1d.../fmi3/FlexLink2DOF.fmu')

:func:`path` looks, in this order, in ``$FLEXLINK_FMU_DIR``, in the FMUs installed with the
package (``fmus/_built/``, used only when built from the sources present), and otherwise builds the
FMU on demand into a per-user cache keyed by a fingerprint of all sources.
"""

from __future__ import annotations

from fmus.errors import FmuBuildError, FmuError, FmuNotFoundError, VariableTableError
from fmus.fmu_cache import available, path, source_fingerprint

__all__ = [
    "FmuBuildError",
    "FmuError",
    "FmuNotFoundError",
    "VariableTableError",
    "available",
    "path",
    "source_fingerprint",
]

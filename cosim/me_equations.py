"""The continuous-time equations of one model-exchange FMU, as raw FMI calls.

The integrators (`cosim.me_cvode`, `cosim.me_euler`) talk to the FMU only through
`ModelEquations`: the raw FMI function pointers fmpy loaded (``fmu._functions['fmi2GetDerivatives']``
...) called with preallocated buffers, so an evaluation of the right-hand side costs the C calls
and no Python allocation. Both integrators return from ``step`` with the FMU's time and continuous
states set to the point reached, and one of `STEP`, `REACHED`, `ROOT`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cosim.instance import CallFailed

#: `step` results: one internal step ended before the stop time ...
STEP = 0
#: ... the stop time was reached ...
REACHED = 1
#: ... an event indicator changed sign (state event located; the FMU is at the crossing).
ROOT = 2


class ModelEquations:
    """The continuous-time equations of one ME FMU as raw FMI calls.

    Every function takes the component first and returns the FMI status (0 OK, 1 warning,
    2 discard, 3 error, 4 fatal); arrays are passed as ctypes ``double *`` (or ctypes arrays).

    Parameters
    ----------
    instance : str
        Instance name (for error messages).
    comp : object
        The FMU component (``fmu.component``).
    nx, nz : int
        Numbers of continuous states and of event indicators.
    functions : dict
        fmpy's raw function table (``fmu._functions``).
    fmi : int
        2 or 3.
    """

    __slots__ = ("instance", "comp", "nx", "nz", "names", "set_time", "set_x", "get_x", "get_dx",
                 "get_z", "get_nominals")

    def __init__(self, instance: str, comp: Any, nx: int, nz: int, functions: dict[str, Callable[..., int]],
                 fmi: int) -> None:
        p = f"fmi{fmi}"
        self.instance = instance
        self.comp = comp
        self.nx = nx
        self.nz = nz
        #: role -> FMI function name
        self.names = {
            "set_time": f"{p}SetTime",
            "set_x": f"{p}SetContinuousStates",
            "get_x": f"{p}GetContinuousStates",
            "get_dx": "fmi2GetDerivatives" if fmi == 2 else "fmi3GetContinuousStateDerivatives",
            "get_z": f"{p}GetEventIndicators",
            "get_nominals": f"{p}GetNominalsOfContinuousStates",
        }
        for role, fname in self.names.items():
            setattr(self, role, functions[fname])

    def failed(self, role: str, status: int) -> CallFailed:
        """The exception for a bad status of the function of ``role``."""
        return CallFailed(self.instance, self.names[role], status)


def crossed(z0: np.ndarray, z1: np.ndarray) -> np.ndarray:
    """Mask of the indicators that changed sign from z0 to z1 (fmpy's and CVODE's rule)."""
    return ((z0 < 0.0) & (z1 >= 0.0)) | ((z0 > 0.0) & (z1 <= 0.0))


__all__ = ["ModelEquations", "crossed", "REACHED", "ROOT", "STEP"]

"""flexlink-cosim: co-simulation, control design and HIL for very lightweight flexible-link robots.

The distribution ships these top-level packages (layers, see ``docs/architecture.md``):

``fmus``        C sources of the FMUs, their variable tables and the build that produces ``.fmu`` files
``cosim``       the co-simulation master on fmpy
``controller``  control design and the real-time control laws (no dependency on cosim or hil)
``hil``         the links between a controller process and a plant (co-simulation or CAN hardware)
``campaigns``   batch disturbance-robustness runs
``flexlink``    the ``flexlink`` command line
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("flexlink-cosim")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+source"

__all__ = ["__version__"]

"""Fractional-order operators: integer-order realisations, Grunwald-Letnikov, discretisation.

The functions most callers need are re-exported here: `discretise`, `state_space_realisation`,
`GrunwaldLetnikovFilter`, `oustaloup`, `refined_oustaloup`, `fit_fractional_power`,
`fit_frequency_response`.
"""

from controller.fractional.approximation import (PAPER1_EQ66, approximation_error, fit_fractional_power,
                                                 fit_frequency_response, oustaloup, refined_oustaloup)
from controller.fractional.discretisation import discretise, state_space_realisation
from controller.fractional.grunwald import GrunwaldLetnikovFilter, gl_weights

__all__ = ["PAPER1_EQ66", "GrunwaldLetnikovFilter", "approximation_error", "discretise",
           "fit_fractional_power", "fit_frequency_response", "gl_weights", "oustaloup",
           "refined_oustaloup", "state_space_realisation"]

"""Fractional-order operators: integer-order realisations, Grunwald-Letnikov, discretisation.

The functions most callers need are re-exported here: `discretise`, `state_space_realisation`,
`GrunwaldLetnikovFilter`, `oustaloup`, `refined_oustaloup`, `fit_fractional_power`,
`fit_frequency_response`, `fit_warp_correction` (the Tustin warping correction of the deployed
discretisation).
"""

from controller.fractional.approximation import (PAPER1_EQ66, approximation_error, fit_fractional_power,
                                                 fit_frequency_response, oustaloup, refined_oustaloup)
from controller.fractional.discretisation import discretise, state_space_realisation
from controller.fractional.grunwald import GrunwaldLetnikovFilter, gl_weights
from controller.fractional.warp_correction import fit_warp_correction

__all__ = ["PAPER1_EQ66", "GrunwaldLetnikovFilter", "approximation_error", "discretise",
           "fit_fractional_power", "fit_frequency_response", "fit_warp_correction", "gl_weights", "oustaloup",
           "refined_oustaloup", "state_space_realisation"]

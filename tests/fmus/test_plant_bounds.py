"""Every plant parameter refuses non-physical values at the moment it is set.

The bad values are written here from the physics (a mass is > 0, a friction torque >= 0, a
breakaway ratio >= 1, the attitude below the vertical ...), not read from the FMU's own
modelDescription.xml: a bound loosened in variables.toml makes these tests fail.
"""

from __future__ import annotations

import math

import pytest
from fmpy.fmi1 import FMICallException

import fmus
from plant_reference import PlantRunner

VERTICAL = math.pi / 2  # paper 1 Remark 1: the model is singular at cos(phi2) = 0

BAD_2DOF = [
    ("l", 0.0), ("l", -0.505), ("m_t", 0.0), ("m_t", -0.01), ("kappa", 0.0), ("kappa", -0.5686),
    ("g", -9.81), ("J1", 0.0), ("J1", -6.2e-3), ("J2", 0.0), ("v1", -0.03), ("v2", -0.03),
    ("Gamma_nlc1", -0.144), ("Gamma_nlc2", -0.126), ("breakaway_ratio1", 0.5), ("breakaway_ratio2", 0.99),
    ("link_damping", -0.01), ("theta2_0", VERTICAL), ("theta2_0", -VERTICAL), ("phi2_0", VERTICAL),
    ("rtol", 0.0), ("rtol", 0.5), ("max_substep", 0.0), ("max_substep", -0.002),
]
BAD_1DOF = [
    ("l", 0.0), ("m", 0.0), ("m", -0.01), ("c", 0.0), ("c", -0.5), ("v0", -0.006), ("J", 0.0),
    ("v", -0.03), ("Gamma_coul", -0.12), ("breakaway_ratio", 0.9), ("K_env", -8.48), ("v_env", -0.18),
    ("contact_side", 2), ("contact_side", -2), ("impedance_mode", 2), ("rtol", 0.0), ("max_substep", 0.0),
]


def _refused(model: str, fmi: int, name: str, value) -> None:
    runner = None
    with pytest.raises(FMICallException) as info:
        runner = PlantRunner(fmus.path(model, fmi=fmi), {name: value}, fmi=fmi)
    if runner is not None:
        runner.close()
    assert "Set" in str(info.value) or "set" in str(info.value), f"{name} = {value} failed later: {info.value}"


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name,value", BAD_2DOF)
def test_flexlink2dof_refuses(fmi: int, name: str, value: float) -> None:
    _refused("FlexLink2DOF", fmi, name, value)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name,value", BAD_1DOF)
def test_flexlink1dof_refuses(fmi: int, name: str, value: float) -> None:
    _refused("FlexLink1DOF", fmi, name, value)

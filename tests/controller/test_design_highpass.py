"""Paper 1 Sec. VI-F high-pass-filter comparator: lambda gains, H_hp(s) and the steady error 0.0443 rad."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.design.attitude import PAPER1_TABLE2
from controller.design.highpass import design_static_gains, highpass_filter, hpf_steady_attitude_error
from controller.errors import DesignError


def test_lambda_gains() -> None:
    lp, lv = design_static_gains(70.0, 20.0)
    assert lp == pytest.approx(136.8, rel=1e-3) and lv == pytest.approx(18.8, rel=1e-3)
    s = 20j
    assert (lp + lv * s) / s**2 == pytest.approx(-np.exp(1j * math.radians(70.0)))
    with pytest.raises(DesignError, match="phi_m"):
        design_static_gains(95.0)


def test_highpass_filter_as_printed() -> None:
    h = highpass_filter(3, 0.5)
    np.testing.assert_allclose(h.num[0][0], [1, 1, 0.5, 0], atol=1e-12)
    np.testing.assert_allclose(h.den[0][0], [1, 1, 0.5, 0.125], atol=1e-12)
    assert abs(complex(h(1e-6j))) < 1e-4 and abs(complex(h(100j))) == pytest.approx(1.0, abs=1e-3)


def test_steady_attitude_error_at_pi_over_8() -> None:
    lp, _ = design_static_gains()
    e2 = hpf_steady_attitude_error(math.pi / 8, lp, PAPER1_TABLE2.Ka, PAPER1_TABLE2.Kg)
    assert abs(e2) == pytest.approx(0.0443, rel=0.01)
    assert abs(e2) * 0.505 == pytest.approx(22.37e-3, rel=0.01)

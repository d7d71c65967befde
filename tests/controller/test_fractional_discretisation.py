"""Discretisation at Ts and the state-space form used by the laws."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from controller.analysis.realisation_report import discretisation_report
from controller.design.outer import design_outer
from controller.errors import RealisationError
from controller.fractional.discretisation import discretise, state_space_realisation


@pytest.mark.parametrize("name", ["foc", "ioc58", "ioc59", "pd65"])
def test_tustin_prewarp_matches_continuous_up_to_nyquist_third(name: str) -> None:
    d = design_outer(name)
    cd = discretise(d.c_prime, 2e-3, "tustin", prewarp=20.0)
    assert cd.dt == 2e-3
    rep = discretisation_report(d.c_prime, cd)
    assert rep.max_magnitude_error_db < 1.0 and rep.max_phase_error_deg < 5.0
    # exact at the pre-warp frequency
    z = np.exp(20j * 2e-3)
    assert complex(cd(z)) == pytest.approx(complex(d.c_prime(20j)), rel=1e-6)


def test_zoh_and_errors() -> None:
    d = design_outer("ioc58")
    cd = discretise(d.c_prime, 1e-3, "zoh")
    assert complex(cd(np.exp(1j * 1e-3))) == pytest.approx(complex(d.c_prime(1j)), rel=0.01)
    with pytest.raises(RealisationError, match="improper"):
        discretise(design_outer("ioc57").c_prime, 1e-3)
    with pytest.raises(RealisationError, match="prewarp"):
        discretise(d.c_prime, 1e-3, "zoh", prewarp=20.0)
    with pytest.raises(RealisationError, match="pi/Ts"):
        discretise(d.c_prime, 1e-3, "tustin", prewarp=5000.0)


def test_state_space_update_reproduces_transfer_function() -> None:
    d = design_outer("foc")
    cd = discretise(d.c_prime, 2e-3, prewarp=20.0)
    A, B, C, D = state_space_realisation(cd)
    assert A.shape == (5, 5) and B.shape == (5,) and C.shape == (5,) and D.shape == ()
    # per-sample recursion vs the transfer function's impulse response
    x = np.zeros(5)
    out = []
    for k in range(300):
        e = 1.0 if k == 0 else 0.0
        out.append(C @ x + D * e)
        x = A @ x + B * e
    impulse = np.zeros(300)
    impulse[0] = 1.0
    ref = lfilter(cd.num[0][0], cd.den[0][0], impulse)     # the difference equation of the TF
    np.testing.assert_allclose(out, ref, rtol=1e-7, atol=1e-9 * np.max(np.abs(ref)))

"""Discretisation of a continuous controller at the sampling period and its state-space realisation."""

from __future__ import annotations

import math

import control
import numpy as np
from scipy.linalg import matrix_balance

from controller.errors import RealisationError

#: Methods accepted by `discretise`.
METHODS: tuple[str, ...] = ("tustin", "zoh", "matched")


def discretise(tf: control.TransferFunction, sample_time: float, method: str = "tustin",
               prewarp: float | None = None) -> control.TransferFunction:
    """Discrete-time version of a proper continuous transfer function.

    Parameters
    ----------
    tf : control.TransferFunction
        Continuous, proper (improper controllers such as ``K s`` must be made proper first).
    sample_time : float
        Ts [s].
    method : str, optional
        ``"tustin"`` (bilinear, optionally pre-warped), ``"zoh"`` or ``"matched"``.
    prewarp : float, optional
        Pre-warping frequency [rad/s] for Tustin (e.g. the crossover ``w_c``); must be below
        the Nyquist frequency ``pi / Ts``.

    Returns
    -------
    control.TransferFunction
        Discrete, with ``dt = sample_time``.
    """
    if not (sample_time > 0 and math.isfinite(sample_time)):
        raise RealisationError(f"discretise: sample_time = {sample_time!r} must be positive")
    if method not in METHODS:
        raise RealisationError(f"discretise: unknown method {method!r}: choose one of {', '.join(METHODS)}")
    if not control.isctime(tf, strict=True):
        raise RealisationError("discretise: the transfer function is already discrete")
    num = np.trim_zeros(np.asarray(tf.num[0][0], dtype=float), "f")
    den = np.trim_zeros(np.asarray(tf.den[0][0], dtype=float), "f")
    if len(num) > len(den):
        raise RealisationError("discretise: improper transfer function (e.g. an ideal derivative K s); make it "
                               "proper first, e.g. OuterDesign.realisable(tau)")
    if prewarp is not None:
        if method != "tustin":
            raise RealisationError("discretise: prewarp applies to the 'tustin' method only")
        if not 0.0 < prewarp < math.pi / sample_time:
            raise RealisationError(f"discretise: prewarp = {prewarp} rad/s must be in (0, pi/Ts = "
                                   f"{math.pi / sample_time:.1f})")
    return control.sample_system(tf, sample_time, method=method, prewarp_frequency=prewarp)


def state_space_realisation(tf_d: control.TransferFunction) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of a SISO (discrete or continuous) transfer function, balanced for conditioning.

    For a discrete ``tf_d`` the per-sample update is ``x <- A x + B e``, ``y = C x + D e`` (compute
    ``y`` before updating ``x``).

    Returns
    -------
    tuple of numpy.ndarray
        ``A`` (n, n), ``B`` (n,), ``C`` (n,), ``D`` scalar array of shape () -- float64, C-contiguous.
    """
    num = np.trim_zeros(np.asarray(tf_d.num[0][0], dtype=float), "f")
    den = np.trim_zeros(np.asarray(tf_d.den[0][0], dtype=float), "f")
    if len(num) > len(den):
        raise RealisationError("state_space_realisation: improper transfer function")
    sys = control.ss(tf_d)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    if A.shape[0] > 0:
        # diagonal similarity T = diag(scale) (LAPACK gebal): A <- T^-1 A T, B <- T^-1 B, C <- C T
        A, (scale, _) = matrix_balance(A, permute=False, separate=True)
        B = B / scale[:, None]
        C = C * scale[None, :]
    return (np.ascontiguousarray(A), np.ascontiguousarray(B[:, 0]), np.ascontiguousarray(C[0, :]),
            np.asarray(D[0, 0]))

"""Real-time Grunwald-Letnikov fractional derivative with short memory (paper 2 (72)-(73)).

``y_k = Ts^-alpha sum_{n=0}^{N-1} w_n x_{k-n}`` with ``w_n = (-1)^n binom(alpha, n)``, computed by the
recursion ``w_0 = 1``, ``w_n = w_{n-1} (1 - (alpha + 1) / n)``. (The OCR of (73) reads
``beta (beta + 1) ... (beta - l + 1) / l!``; the generalised binomial is
``beta (beta - 1) ... (beta - l + 1) / l!``, which is what the GL definition needs and what is used here.)

Pitfalls handled or reported
----------------------------
* **Truncated-kernel DC gain.** The exact D^alpha (alpha > 0) has zero DC gain; the kernel truncated
  to N terms does not: ``dc_gain = Ts^-alpha sum w_n`` (= -0.75 for alpha = 1.44, Ts = 1 ms,
  N = 500). A constant input therefore gives a constant output ``dc_gain * x`` and a ramp a growing
  one. `GrunwaldLetnikovFilter.dc_gain` reports it; ``remove_dc=True`` subtracts ``dc_gain * x_k``
  (equivalently adds ``-sum w`` to the oldest weight), which restores a zero DC gain and the
  steady-state offset rejection of the ideal operator, at the price of a slightly different
  low-frequency response (reported by `frequency_response`).
* **Start-up kick.** With a zero history, the first sample ``x_0`` gives ``Ts^-alpha x_0`` (about
  2e4 x_0 for alpha = 1.44, Ts = 1 ms). ``prefill=True`` fills the history with the first sample.
"""

from __future__ import annotations

import math

import numpy as np

from controller.errors import RealisationError


def gl_weights(alpha: float, memory: int) -> np.ndarray:
    """The first ``memory`` Grunwald-Letnikov weights ``(-1)^n binom(alpha, n)``."""
    if memory < 1:
        raise RealisationError(f"Grunwald-Letnikov: memory N = {memory} must be >= 1")
    w = np.empty(memory)
    w[0] = 1.0
    for n in range(1, memory):
        w[n] = w[n - 1] * (1.0 - (alpha + 1.0) / n)
    return w


class GrunwaldLetnikovFilter:
    """``D^alpha`` of a sampled signal with short memory N (paper 2 (72)), one sample per `step`.

    Parameters
    ----------
    alpha : float
        Order (paper 2 (70): 1.6).
    sample_time : float
        Ts [s] (paper 2: 1e-3).
    memory : int, optional
        N, number of kernel terms (paper 2: 500).
    prefill : bool, optional
        Fill the history with the first sample seen (avoids the start-up kick).
    remove_dc : bool, optional
        Subtract the truncated-kernel DC gain (see module docstring). Default False (paper's (72)).

    Notes
    -----
    The step uses a preallocated doubled ring buffer (each sample written twice, ``N`` apart) so the
    history is always one contiguous slice, and one ``numpy.dot``: no allocation per sample.
    """

    def __init__(self, alpha: float, sample_time: float, memory: int = 500, prefill: bool = True,
                 remove_dc: bool = False) -> None:
        if not math.isfinite(alpha):
            raise RealisationError(f"Grunwald-Letnikov: alpha = {alpha!r} must be finite")
        if not (sample_time > 0 and math.isfinite(sample_time)):
            raise RealisationError(f"Grunwald-Letnikov: sample_time = {sample_time!r} must be positive")
        self.alpha = float(alpha)
        self.sample_time = float(sample_time)
        self.memory = int(memory)
        self.prefill = bool(prefill)
        self.remove_dc = bool(remove_dc)
        w = gl_weights(self.alpha, self.memory) * self.sample_time ** (-self.alpha)
        self._raw_dc = float(w.sum())
        if self.remove_dc:
            w[-1] -= self._raw_dc
        # reversed so that dot(history_oldest_first, _kernel) = sum w_n x_{k-n}
        self._kernel = np.ascontiguousarray(w[::-1])
        self._buf = np.zeros(2 * self.memory)
        self._pos = 0
        self._started = False

    @property
    def dc_gain(self) -> float:
        """DC gain of the kernel in use (0 with ``remove_dc``; e.g. -0.75 for 1.44 / 1 ms / 500 without)."""
        return float(self._kernel.sum())

    @property
    def truncation_dc_gain(self) -> float:
        """DC gain of the truncated kernel of (72) itself, whatever ``remove_dc`` says."""
        return self._raw_dc

    def reset(self, x0: float | None = None) -> None:
        """Clear the history; with ``x0``, fill it with ``x0`` (as if the input had always been ``x0``)."""
        if x0 is None:
            self._buf.fill(0.0)
            self._started = False
        else:
            self._buf.fill(float(x0))
            self._started = True
        self._pos = 0

    def step(self, x: float) -> float:
        """Push sample ``x`` and return ``D^alpha x`` at this sample."""
        if not self._started:
            if self.prefill:
                self._buf.fill(x)
            self._started = True
        n = self.memory
        pos = self._pos
        self._buf[pos] = x
        self._buf[pos + n] = x
        pos += 1
        if pos == n:
            pos = 0
        self._pos = pos
        # buf[pos : pos + n] holds the last n samples, oldest first
        return float(np.dot(self._buf[pos:pos + n], self._kernel))

    def frequency_response(self, w: np.ndarray) -> np.ndarray:
        """Frequency response of the FIR kernel at ``w`` [rad/s] (``z = exp(j w Ts)``)."""
        w = np.asarray(w, dtype=float)
        taps = self._kernel[::-1]
        z_inv = np.exp(-1j * np.outer(w, np.arange(self.memory)) * self.sample_time)
        return z_inv @ taps

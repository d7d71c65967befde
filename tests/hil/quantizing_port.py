"""Test oracle: an in-process port that rounds exactly as the CAN frames do (independent of hil)."""

from __future__ import annotations

import numpy as np

# re-derived from docs/can_protocol.md, not imported from hil: one encoder count of 2000 counts/rev
# before a 100:1 gear, 1 uN.m, 20 uV
ANGLE_LSB = 2 * np.pi / 200000
TORQUE_LSB = 1e-6
VOLT_LSB = 2e-5


class QuantizingLawPort:
    """``LawPort`` whose measured signals and commands pass through the CAN scaling."""

    def __init__(self, law) -> None:
        self.law = law
        self.measured = tuple(law.measured)
        self.commands = tuple(law.commands)
        self.sample_time = law.sample_time
        self._lsb = np.array([ANGLE_LSB if m.startswith("theta") else TORQUE_LSB for m in self.measured])
        self._q = np.zeros(len(self.measured))

    def reset(self) -> None:
        self.law.reset()

    def exchange(self, t, measured, out) -> None:
        np.multiply(np.round(measured / self._lsb), self._lsb, out=self._q)
        self.law.step(t, self._q, out)
        out[:] = np.round(out / VOLT_LSB) * VOLT_LSB

    def close(self) -> None:
        pass

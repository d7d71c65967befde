"""What a CAN link node reports at the end of a session (printed as JSON by the CLI)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hil.e2e_monitor import RejectCounts


@dataclass
class LinkReport:
    """Outcome of a controller or rig session on the CAN link.

    Attributes
    ----------
    role : str
        ``"controller"`` or ``"rig"``.
    ok : bool
        True when the session ended normally (the rig finished its run, no safety reaction).
    reason : str
        Why it ended (human-readable).
    code : str
        Fault code sent (``NONE`` when ok), see ``hil.protocol.FAULT_CODES``.
    steps : int
        Steps served (controller) or simulated (rig).
    counts : RejectCounts
        Rejected frames by message and reason, lost frames.
    extra : dict
        Timing figures (deadline misses, latencies), safe-stop step ...
    """

    role: str
    ok: bool = True
    reason: str = ""
    code: str = "NONE"
    steps: int = 0
    counts: RejectCounts = field(default_factory=RejectCounts)
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return {"role": self.role, "ok": self.ok, "reason": self.reason, "code": self.code,
                "steps": self.steps, **self.counts.as_dict(), **self.extra}

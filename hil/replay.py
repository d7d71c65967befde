"""Offline use of recorded CAN logs (BLF/ASC written by ``--log``): replay against a control law,
and turn the strain-gauge torques of a log taken at rest into a StrainGauge playback file.

`replay_log` feeds the logged sensor frames of each SYNC to a control law in this process -- with
the same checks as the live controller (`FrameCodec`) -- and compares the law's commands with the
logged ``FLX_Command`` answering that SYNC (a log of the same controller reproduces them to half a
command LSB: the logged ones are quantised by the frame).

`torques_to_csv` writes ``time,value`` rows (StrainGauge ``playback_file`` format, fmus/models/
StrainGauge/METHOD.md): time = SYNC step x Ts (simulation time, strictly increasing), value = the
torque of the chosen channel received before that SYNC, in N m -- use it with the gauge's
``disturbance_unit = 0``. A log taken at rest with a horizontal link has a true coupling torque of
~0, so the file is the sensor's own offset + noise; ``remove_mean`` keeps only the noise.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.errors import FrameRejected, LinkError, ProtocolError
from hil.protocol import ANGLES, COMMAND, SYNC, TORQUES, FrameCodec, command_slots, measured_slots

logger = logging.getLogger(__name__)


def read_log(path: str | Path) -> Iterator[can.Message]:
    """Messages of a ``.blf`` / ``.asc`` log, in file order."""
    path = Path(path)
    if not path.is_file():
        raise LinkError(f"CAN log {path} does not exist")
    if path.suffix.lower() not in (".blf", ".asc"):
        raise LinkError(f"CAN log {path}: expected a .blf or .asc file")
    try:
        yield from can.LogReader(str(path))
    except (ValueError, OSError, can.CanError) as exc:
        raise LinkError(f"cannot read CAN log {path}: {exc}") from exc


class _LogFrames:
    """Checked frames of a log, split into the rig's and the controller's streams."""

    def __init__(self) -> None:
        self.from_rig = FrameCodec(node="Controller")
        self.from_ctrl = FrameCodec(node="Rig")

    def decode(self, msg: can.Message) -> Any:
        for codec in (self.from_rig, self.from_ctrl):
            try:
                frame = codec.decode(msg, now=msg.timestamp)
            except FrameRejected as exc:
                logger.warning("log frame rejected: %s", exc)
                return None
            if frame is not None:
                return frame
        return None


def replay_log(path: str | Path, law: Any) -> dict[str, Any]:
    """Replay the SYNC steps of a log against ``law``; returns a report.

    Returns
    -------
    dict
        ``steps``, ``compared`` (steps with a logged command), ``max_abs_command_diff_V``,
        ``worse_than_half_lsb`` (steps whose commands differ by more than half a command LSB),
        ``rejected`` (frames of the log that failed the checks).
    """
    frames = _LogFrames()
    slots = measured_slots(law.measured)
    cmd_sigs = command_slots(law.commands)
    lsb = frames.from_ctrl.spec(COMMAND).message.get_signal_by_name("Q1").scale
    sensors: dict[str, dict[str, float]] = {}
    measured = np.zeros(len(slots))
    out = np.zeros(len(cmd_sigs))
    pending: dict[int, np.ndarray] = {}
    ts = float(law.sample_time)
    law.reset()
    steps = compared = worse = 0
    max_diff = 0.0
    for msg in read_log(path):
        frame = frames.decode(msg)
        if frame is None:
            continue
        if frame.name in (ANGLES, TORQUES):
            sensors[frame.name] = frame.values
        elif frame.name == SYNC:
            period_us = int(frame.values["Period"])
            if period_us != int(round(ts * 1e6)):
                raise ProtocolError(f"the log was sampled every {period_us} us, the law has Ts = {ts} s")
            if ANGLES not in sensors or TORQUES not in sensors:
                continue
            for i, (fname, sig) in enumerate(slots):
                measured[i] = sensors[fname][sig]
            step = int(frame.values["Step"])
            law.step(step * ts, measured, out)
            pending[step & 0xFF] = out.copy()
            steps += 1
        elif frame.name == COMMAND:
            mine = pending.pop(int(frame.values["StepEcho"]), None)
            if mine is None:
                continue
            logged = np.array([frame.values[s] for s in cmd_sigs])
            diff = float(np.max(np.abs(logged - mine))) if len(mine) else 0.0
            max_diff = max(max_diff, diff)
            compared += 1
            worse += diff > lsb / 2 * (1 + 1e-9)
    return {
        "log": str(path), "law": getattr(law, "name", type(law).__name__), "steps": steps,
        "compared": compared, "max_abs_command_diff_V": max_diff, "command_lsb_V": lsb,
        "worse_than_half_lsb": int(worse),
        "rejected": frames.from_rig.counts.total + frames.from_ctrl.counts.total,
    }


def torques_to_csv(path: str | Path, csv_path: str | Path, channel: int = 1, remove_mean: bool = False) -> int:
    """Write the channel-``channel`` torques of a log as a StrainGauge playback CSV; returns rows."""
    if channel not in (1, 2):
        raise ProtocolError(f"torque channel {channel}: choose 1 or 2")
    frames = _LogFrames()
    sig = f"Gamma{channel}"
    last: float | None = None
    times: list[float] = []
    values: list[float] = []
    for msg in read_log(path):
        frame = frames.decode(msg)
        if frame is None:
            continue
        if frame.name == TORQUES:
            last = float(frame.values[sig])
        elif frame.name == SYNC and last is not None:
            t = int(frame.values["Step"]) * int(frame.values["Period"]) * 1e-6
            if times and t <= times[-1]:
                continue
            times.append(t)
            values.append(last)
    if not times:
        raise LinkError(f"CAN log {path} holds no {TORQUES} frame followed by a {SYNC}")
    x = np.asarray(values)
    if remove_mean:
        x = x - x.mean()
    out = Path(csv_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=out.name, suffix=".tmp")
    with os.fdopen(fd, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "value"])
        for t, v in zip(times, x):
            if math.isfinite(v):
                w.writerow([repr(t), repr(float(v))])
    os.replace(tmp, out)
    return len(times)

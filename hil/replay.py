"""Offline use of recorded CAN logs (BLF/ASC written by ``--log``): replay against a control law,
and turn the strain-gauge torques of a log taken at rest into a StrainGauge playback file.

`replay_log` feeds the logged sensor frames of each step (either layout, `hil.protocol.StepAssembler`)
to a control law in this process -- with the same checks as the live controller (`FrameCodec`) --
and compares the law's commands with the logged command answering that step (a log of the same
controller reproduces them to half a command LSB: the logged ones are quantised by the frame).

`torques_to_csv` writes ``time,value`` rows (StrainGauge ``playback_file`` format, fmus/models/
StrainGauge/METHOD.md): time = step x Ts (simulation time, strictly increasing), value = the
torque of the chosen channel of that step, in N m -- use it with the gauge's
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
from hil.protocol import (COMMAND, SENSOR_INDEX, SENSORS1, STEP_FD, TORQUES, FrameCodec, RxFrame, StepAssembler,
                          command_slots, measured_index, step_layout)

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

    def decode(self, msg: can.Message) -> RxFrame | None:
        for codec in (self.from_rig, self.from_ctrl):
            try:
                frame = codec.decode_fast(msg, msg.timestamp)
            except FrameRejected as exc:
                logger.warning("log frame rejected: %s", exc)
                return None
            if frame is not None:
                return frame
        return None


def replay_log(path: str | Path, law: Any) -> dict[str, Any]:
    """Replay the steps of a log (any layout) against ``law``; returns a report.

    Returns
    -------
    dict
        ``steps``, ``compared`` (steps with a logged command), ``max_abs_command_diff_V``,
        ``worse_than_half_lsb`` (steps whose commands differ by more than half a command LSB),
        ``rejected`` (frames of the log that failed the checks), ``layout``.
    """
    frames = _LogFrames()
    steps_of = StepAssembler()
    meas_idx = measured_index(law.measured)
    cmd_sigs = command_slots(law.commands)
    lsb = frames.from_ctrl.message(COMMAND).get_signal_by_name("Q1").scale
    measured = np.zeros(len(meas_idx))
    out = np.zeros(len(cmd_sigs))
    pending: dict[int, np.ndarray] = {}
    ts = float(law.sample_time)
    law.reset()
    steps = compared = worse = 0
    max_diff = 0.0
    layout = None
    for msg in read_log(path):
        frame = frames.decode(msg)
        if frame is None:
            continue
        if frame.role == "command":
            modulo = step_layout(frame.layout or "classic").step_modulo
            mine = pending.pop(int(frame.get("StepEcho")) % modulo, None)
            if mine is None:
                continue
            logged = np.array([frame.get(s) for s in cmd_sigs])
            diff = float(np.max(np.abs(logged - mine))) if len(mine) else 0.0
            max_diff = max(max_diff, diff)
            compared += 1
            worse += diff > lsb / 2 * (1 + 1e-9)
            continue
        step = steps_of.feed(frame)
        if step is None:
            continue
        period_us = steps_of.period_us
        if period_us != int(round(ts * 1e6)):
            raise ProtocolError(f"the log was sampled every {period_us} us, the law has Ts = {ts} s")
        if not all(steps_of.seen[i] for i in meas_idx):
            continue
        for j, i in enumerate(meas_idx):
            measured[j] = steps_of.sensors[i]
        law.step(step * ts, measured, out)
        layout = steps_of.layout
        pending[step % step_layout(layout or "classic").step_modulo] = out.copy()
        steps += 1
    return {
        "log": str(path), "law": getattr(law, "name", type(law).__name__), "layout": layout, "steps": steps,
        "compared": compared, "max_abs_command_diff_V": max_diff, "command_lsb_V": lsb,
        "worse_than_half_lsb": int(worse),
        "rejected": frames.from_rig.counts.total + frames.from_ctrl.counts.total,
    }


def torques_to_csv(path: str | Path, csv_path: str | Path, channel: int = 1, remove_mean: bool = False) -> int:
    """Write the channel-``channel`` torques of a log as a StrainGauge playback CSV; returns rows."""
    if channel not in (1, 2):
        raise ProtocolError(f"torque channel {channel}: choose 1 or 2")
    frames = _LogFrames()
    steps_of = StepAssembler()
    index = SENSOR_INDEX[f"Gamma{channel}"]
    times: list[float] = []
    values: list[float] = []
    for msg in read_log(path):
        frame = frames.decode(msg)
        if frame is None:
            continue
        step = steps_of.feed(frame)
        if step is None or not steps_of.seen[index] or steps_of.period_us is None:
            continue
        t = step * steps_of.period_us * 1e-6
        if times and t <= times[-1]:
            continue
        times.append(t)
        values.append(steps_of.sensors[index])
    if not times:
        raise LinkError(f"CAN log {path} holds no step with torques (no {TORQUES}, {SENSORS1} or {STEP_FD} "
                        "frame after a timebase)")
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

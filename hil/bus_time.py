"""Bus time of the protocol's frames: worst-case bits per frame and per step, for the bus-load
tables of docs/can_protocol.md and the benchmarks."""

from __future__ import annotations

import math

import cantools

from hil.protocol import StepLayout, default_database

def frame_bits(length: int, fd: bool = False) -> tuple[int, int]:
    """Worst-case bits of one data frame with an 11-bit id: ``(nominal-rate bits, data-rate bits)``.

    Classic CAN: everything at the nominal rate, 47 + 8 n bits plus up to (34 + 8 n - 1) // 4 stuff
    bits (135 bits for 8 bytes), the 3-bit intermission included. CAN FD with bit-rate switch: SOF to
    BRS (17 bits + 4 stuff bits), CRC delimiter, ACK, EOF and intermission (14 bits) at the nominal
    rate; ESI, DLC, data, stuff count (4 + 1 fixed stuff bit), CRC (17 bits up to 16 bytes, else 21)
    with its fixed stuff bits (one per 4 bits) and up to (5 + 8 n - 1) // 4 dynamic stuff bits at the
    data rate (ISO 11898-1:2015).
    """
    if not fd:
        if not 0 <= length <= 8:
            raise ValueError(f"a classic frame has 0..8 data bytes, not {length}")
        stuffed = 34 + 8 * length
        return 13 + stuffed + (stuffed - 1) // 4, 0
    if length not in (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64):
        raise ValueError(f"no CAN FD frame has {length} data bytes")
    crc = 17 if length <= 16 else 21
    dynamic = 5 + 8 * length
    data = dynamic + (dynamic - 1) // 4 + 5 + crc + math.ceil(crc / 4)
    return 17 + 4 + 14, data


def step_bus_time(layout: StepLayout, bitrate: float, data_bitrate: float | None = None,
                  database: cantools.database.can.Database | None = None) -> float:
    """Worst-case bus time of one step's frames (rig frames + command) [s]."""
    db = database if database is not None else default_database()
    total = 0.0
    for name in (*layout.rig_frames, layout.command):
        m = db.get_message_by_name(name)
        nominal, data = frame_bits(m.length, m.is_fd)
        total += nominal / bitrate + (data / (data_bitrate or bitrate) if data else 0.0)
    return total



__all__ = ["frame_bits", "step_bus_time"]

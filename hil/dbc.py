"""The message set file ``hil/flexlink.dbc``: loading it, its E2E attributes, the generated codecs.

The DBC carries the E2E profile 2 configuration of every message as attributes, so that a tool
that reads only the DBC can protect and check frames:

=========================  =========  ======================================================
attribute                  object     value
=========================  =========  ======================================================
``E2E_DataIDRule``         database   ``data_id(frame_id, counter) = (frame_id + 0x11 * counter) mod 256``
``E2E_Profile``            message    ``P02``
``E2E_DataIDs``            message    the 16 data IDs of counters 0..15, ``0x..`` comma-separated
``E2E_MaxDeltaCounter``    message    2 (MaxDeltaCounterInit of the receiver)
``E2E_SyncCounter``        message    2 (SyncCounterInit of the receiver)
=========================  =========  ======================================================

cantools' DBC reader keeps them as plain attributes; `load_database` (and `attach_e2e` for a
database loaded elsewhere) turns them into cantools' own AUTOSAR E2E properties
(``message.autosar.e2e.data_ids``), so that
``cantools.autosar.end_to_end.compute_profile2_crc(payload, message)`` /
``check_profile2_crc`` / ``apply_profile2_crc`` work from the Message. `load_database` also checks
that the listed IDs follow the rule (`data_id`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import cantools

from hil.errors import ProtocolError
from hil.fastcodec import FastMessage

logger = logging.getLogger(__name__)

DBC_PATH = Path(__file__).with_name("flexlink.dbc")
E2E_PROFILE = "P02"


def data_id(frame_id: int, counter: int) -> int:
    """Profile 2 data ID of ``frame_id`` for alive counter ``counter``: ``(frame_id + 0x11 *
    counter) mod 256`` (the DBC's ``E2E_DataIDRule``)."""
    return (frame_id + 0x11 * counter) & 0xFF


def e2e_data_ids(message: Any) -> list[int]:
    """The 16 data IDs of ``message`` from its DBC attribute ``E2E_DataIDs``.

    Raises
    ------
    ProtocolError
        The attribute is missing or does not hold 16 IDs of 0..255.
    """
    attrs = getattr(getattr(message, "dbc", None), "attributes", None) or {}
    attr = attrs.get("E2E_DataIDs")
    if attr is None:
        raise ProtocolError(f"{message.name}: no E2E_DataIDs attribute in the DBC; use hil/flexlink.dbc of "
                            "protocol version 2")
    try:
        ids = [int(x, 0) for x in str(attr.value).split(",")]
    except ValueError:
        ids = []
    if len(ids) != 16 or not all(0 <= i <= 255 for i in ids):
        raise ProtocolError(f"{message.name}: E2E_DataIDs = {attr.value!r}, expected 16 data IDs 0x00..0xFF")
    return ids


def attach_e2e(database: cantools.database.can.Database) -> cantools.database.can.Database:
    """Give every profile-2 message of ``database`` cantools' E2E properties from its DBC attributes
    (``message.autosar.e2e``: ``data_ids``, ``payload_length``, ``category = "P02"``); returns it.

    Raises
    ------
    ProtocolError
        A message without valid ``E2E_DataIDs``, or whose IDs do not follow ``data_id``.
    """
    from cantools.database.can.formats.arxml.end_to_end_properties import AutosarEnd2EndProperties
    from cantools.database.can.formats.arxml.message_specifics import AutosarMessageSpecifics

    for m in database.messages:
        ids = e2e_data_ids(m)
        expected = [data_id(m.frame_id, c) for c in range(16)]
        if ids != expected:
            raise ProtocolError(f"{m.name}: E2E_DataIDs {ids} do not follow the DBC's E2E_DataIDRule "
                                f"(expected {expected})")
        e2e = AutosarEnd2EndProperties()
        e2e.category = E2E_PROFILE
        e2e.data_ids = ids
        e2e.payload_length = m.length
        specifics = m.autosar if m.autosar is not None else AutosarMessageSpecifics()
        specifics.e2e = e2e
        m.autosar = specifics
    return database


def load_database(path: str | Path = DBC_PATH) -> cantools.database.can.Database:
    """Load the DBC strictly (overlapping signals, bad lengths raise `ProtocolError`) with its E2E
    properties attached (`attach_e2e`)."""
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise ProtocolError(f"cannot load the CAN database {path}: {exc}") from exc
    return attach_e2e(db)


_DEFAULT_DB: cantools.database.can.Database | None = None


def default_database() -> cantools.database.can.Database:
    """``hil/flexlink.dbc``, loaded once per process (read-only: shared by every codec)."""
    global _DEFAULT_DB
    if _DEFAULT_DB is None:
        _DEFAULT_DB = load_database()
    return _DEFAULT_DB


def fast_messages(database: cantools.database.can.Database) -> dict[str, FastMessage]:
    """The generated codec (`hil.fastcodec.FastMessage`) of every message of ``database``, by name
    (generated once per database object; the data IDs are the DBC's ``E2E_DataIDs``)."""
    got = getattr(database, "_flexlink_fast", None)
    if got is None:
        got = {m.name: FastMessage(m, e2e_data_ids(m)) for m in database.messages}
        database._flexlink_fast = got  # type: ignore[attr-defined]
    return got

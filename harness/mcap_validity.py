"""Integrity checks of an MCAP file that the mcap library's reader leaves to its caller.

The reader (``validate_crcs=True``) checks the chunk CRCs and the data-section
CRC.  It does not check the summary section's CRC (in the footer), so a
flipped byte in a schema or channel record of the summary goes unseen; nor
does it compare the copies of a schema written twice (in a chunk and in the
summary) or parse a schema's JSON.  These functions do, on records the
library has already parsed; nothing here parses MCAP records itself.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path

from mcap.records import Channel, Footer, Schema
from mcap.stream_reader import MAGIC_SIZE
from mcap.writer import MCAP0_MAGIC

#: Bytes of the footer's ``summary_crc`` field, the last field before the closing magic.
_CRC_SIZE = 4


def looks_like_mcap(path: Path) -> bool:
    """True if the file starts or ends with the MCAP magic bytes (a damaged log still has one of them)."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(MAGIC_SIZE)
        if head == MCAP0_MAGIC:
            return True
        if size < 2 * MAGIC_SIZE:
            return False
        f.seek(size - MAGIC_SIZE)
        return f.read(MAGIC_SIZE) == MCAP0_MAGIC


def summary_crc_problem(path: Path, footer: Footer) -> str | None:
    """Why the summary section fails its CRC (the footer's ``summary_crc``), or None if it passes.

    Per the MCAP specification the CRC covers every byte from the start of the
    summary section through the footer's ``summary_offset_start`` field.
    """
    if footer.summary_start == 0:
        return None  # no summary section: reported by the caller
    if footer.summary_crc == 0:
        return "the summary section has no CRC"
    end = path.stat().st_size - MAGIC_SIZE - _CRC_SIZE
    if not 0 < footer.summary_start < end:
        return f"the footer's summary_start {footer.summary_start} points outside the file"
    with open(path, "rb") as f:
        f.seek(footer.summary_start)
        crc = zlib.crc32(f.read(end - footer.summary_start))
    if crc != footer.summary_crc:
        return f"summary section CRC mismatch: footer says {footer.summary_crc:#010x}, bytes give {crc:#010x}"
    return None


def record_problems(schemas: list[Schema], channels: list[Channel]) -> list[str]:
    """Problems of the schema and channel records found anywhere in the file.

    Every copy of a record with the same id must be identical, and a schema
    whose encoding is ``jsonschema`` must hold a JSON object.
    """
    problems: list[str] = []
    seen_schemas: dict[int, Schema] = {}
    for s in schemas:
        first = seen_schemas.setdefault(s.id, s)
        if (first.name, first.encoding, bytes(first.data)) != (s.name, s.encoding, bytes(s.data)):
            problems.append(f"schema {s.id} is written twice with different contents ({first.name!r}, {s.name!r})")
            continue
        if first is s and s.encoding == "jsonschema":
            try:
                doc = json.loads(bytes(s.data))
            except ValueError as exc:  # UnicodeDecodeError is a ValueError
                problems.append(f"schema {s.id} ({s.name}) is not valid JSON: {exc}")
                continue
            if not isinstance(doc, dict):
                problems.append(f"schema {s.id} ({s.name}) is JSON but not an object")
    seen_channels: dict[int, Channel] = {}
    for c in channels:
        first = seen_channels.setdefault(c.id, c)
        if (first.topic, first.schema_id, first.message_encoding, first.metadata) != (c.topic, c.schema_id, c.message_encoding, c.metadata):
            problems.append(f"channel {c.id} is written twice with different contents ({first.topic!r}, {c.topic!r})")
        elif c.schema_id and c.schema_id not in seen_schemas and first is c:
            problems.append(f"channel {c.id} ({c.topic}) names schema {c.schema_id}, which the file does not hold")
    return problems

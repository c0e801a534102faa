"""Many MCAP Message records into a writer's chunks at once, byte for byte what ``Writer.add_message`` writes.

:func:`add_messages_bulk` packs each message's header itself and joins a
chunk's records into one write; the writer still closes, compresses and
indexes the chunks.  :func:`xval.harness.mcap_write.write_scenario_mcap` uses it
and falls back to ``add_message`` when it declines.
"""

from __future__ import annotations

import struct
from collections import Counter

from mcap.writer import Writer

from xval.harness.mcap_messages import Message

__all__ = ["STOCK_ADD_MESSAGE", "add_messages_bulk"]

#: The library's own ``Writer.add_message``, whose records :func:`add_messages_bulk` reproduces.
STOCK_ADD_MESSAGE = Writer.add_message
#: A Message record's opcode, length, channel id, sequence, log and publish time (MCAP specification, "Message").
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")


def add_messages_bulk(w: Writer, channel_ids: dict[str, int], messages: list[Message]) -> bool:
    """Every message into ``w``'s chunks at once: the same bytes as ``w.add_message`` one by one.

    ``Writer.add_message`` costs ~6 us a message in Python (a record object, five
    small writes and a seek into the chunk buffer, the statistics); here each
    message is one packed header and its data, joined per chunk, and the
    chunk builder, the statistics and the chunk-closing rule (a chunk is
    closed once it holds more than ``chunk_size`` bytes) are updated as
    ``add_message`` updates them.  The chunks themselves are still closed,
    compressed and indexed by the writer.  Returns False, writing nothing,
    when this ``mcap`` version's writer lacks the state used here, or when
    ``add_message`` is not the library's own (a subclass or a wrapper): the
    caller then adds the messages one by one through it.
    """
    if type(w).add_message is not STOCK_ADD_MESSAGE:
        return False
    try:
        cb = w._Writer__chunk_builder  # type: ignore[attr-defined]
        stats = w._Writer__statistics  # type: ignore[attr-defined]
        chunk_size = w._Writer__chunk_size  # type: ignore[attr-defined]
        close_chunk = w._Writer__finalize_chunk  # type: ignore[attr-defined]
        cb.record_writer.count, cb.num_messages, cb.message_indices, stats.channel_message_counts  # noqa: B018
    except AttributeError:
        return False
    if cb is None:  # unchunked file: nothing to batch
        return False
    from mcap.records import MessageIndex

    head = _MESSAGE_HEAD.pack
    seq: Counter[int] = Counter()
    parts: list[bytes] = []
    index: dict[int, list[tuple[int, int]]] = {}
    offset = cb.record_writer.count  # the first chunk already holds the schemas and channels
    lo = hi = 0
    count = 0

    def flush() -> None:
        """The messages gathered so far into the open chunk, as add_message leaves it."""
        if not count:
            return
        cb.record_writer.write(b"".join(parts))
        cb.message_start_time = lo if cb.num_messages == 0 else min(cb.message_start_time, lo)
        cb.message_end_time = max(cb.message_end_time, hi)
        cb.num_messages += count
        for ch, records in index.items():
            if ch in cb.message_indices and cb.message_indices[ch].records:
                cb.message_indices[ch].records.extend(records)
            else:
                cb.message_indices[ch] = MessageIndex(channel_id=ch, records=records)
            stats.channel_message_counts[ch] += len(records)
        stats.message_start_time = lo if stats.message_count == 0 else min(stats.message_start_time, lo)
        stats.message_end_time = max(stats.message_end_time, hi)
        stats.message_count += count

    for ns, topic, data in messages:
        ch = channel_ids[topic]
        s = seq[ch]
        seq[ch] = s + 1
        if count == 0:
            lo = hi = ns
        elif ns < lo:
            lo = ns
        elif ns > hi:
            hi = ns
        records = index.get(ch)
        if records is None:
            records = index[ch] = []
        records.append((ns, offset))
        parts.append(head(0x05, 22 + len(data), ch, s, ns, ns))
        parts.append(data)
        offset += 31 + len(data)
        count += 1
        if offset > chunk_size:  # add_message's rule: close the chunk once it outgrows chunk_size
            flush()
            close_chunk()
            parts, index, offset, count = [], {}, cb.record_writer.count, 0
    flush()
    return True

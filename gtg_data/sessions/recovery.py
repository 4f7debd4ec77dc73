"""Records of a possibly damaged MCAP file: skip damaged chunks instead of stopping at the first one.

With an intact summary section (footer + summary, its CRC checked) every chunk is read from its offset in
the chunk index, so one corrupt chunk, or a corrupt length field that would derail a linear pass, loses only
that chunk's messages (start and end times from the index). Without a summary (a truncated recording) the
records are read in order and after a damaged record the file is scanned forward for the next chunk whose
CRC checks, so only the damaged part is lost. Chunk CRCs are always validated.
"""

from __future__ import annotations

import dataclasses
import io
import struct
import zlib
from dataclasses import dataclass

from mcap.records import Chunk, ChunkIndex, Footer, Message, MetadataIndex
from mcap.stream_reader import StreamReader

from gtg_data.errors import McapRecordError, NotMcapError

MAGIC = b"\x89MCAP0\r\n"
_OP_CHUNK, _OP_FOOTER = 0x06, 0x02
_FOOTER_LEN = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc
_CHUNK_MIN = 8 + 8 + 8 + 4 + 4 + 8  # chunk fields before the records: times, size, crc, compression, length


@dataclass(frozen=True, kw_only=True)
class LostRange:
    """A damaged, skipped part of the file: where it is and the log times of the messages it held."""

    offset: int
    length: int | None  # bytes skipped (None: to the end of the file)
    start_ns: int | None  # first / last message log time it held (from the chunk index), or the times of the
    end_ns: int | None  # intact messages around it when there is no index
    reason: str
    exact_times: bool = True  # False: times bracket the gap (no chunk index), not the lost messages themselves

    def describe(self) -> str:
        where = f"bytes {self.offset}..{self.offset + self.length}" if self.length is not None else \
            f"bytes {self.offset}..end"
        if self.start_ns is None and self.end_ns is None:
            when = "unknown time range"
        elif self.exact_times:
            when = f"messages t={self.start_ns}..{self.end_ns} ns"
        else:
            when = f"messages between t={self.start_ns} and t={self.end_ns} ns"
        return f"lost {where} ({when}): {self.reason}"


@dataclass(frozen=True, kw_only=True)
class Recovered:
    records: list  # (offset, record) in file order; chunk contents expanded
    lost: list[LostRange]
    footer: bool  # the footer was read (the recording was closed)
    stopped_at: int | None  # offset where nothing more could be read (truncated tail), None otherwise
    used_index: bool  # records came through the summary's chunk index


def _parse_at(buf, offset: int, end: int | None = None) -> tuple[list, int]:
    """The records of the one top-level record at `offset` (a chunk expanded, CRC checked) and the next offset."""
    n = len(buf)
    if offset + 9 > n:
        raise McapRecordError(offset, "record header cut off (truncated file)")
    opcode = buf[offset]
    (length,) = struct.unpack_from("<Q", buf, offset + 1)
    stop = offset + 9 + length
    if stop > n or (end is not None and stop != end):
        raise McapRecordError(offset, f"record length {length} runs past the end of the file" if stop > n else
                   f"record length {length} does not match the chunk index")
    if opcode == _OP_CHUNK and length < _CHUNK_MIN:
        raise McapRecordError(offset, f"chunk record of {length} bytes is too short")
    bio = io.BytesIO(bytes(buf[offset:stop]))
    records = []
    it = StreamReader(bio, skip_magic=True, validate_crcs=True, record_size_limit=None).records
    try:
        while True:
            records.append(next(it))
    except StopIteration:
        pass
    except Exception as exc:  # noqa: BLE001 - EOF after the record is the normal end; anything else is damage
        if bio.tell() != stop - offset or (opcode == _OP_CHUNK and not records):
            raise McapRecordError(offset, f"{type(exc).__name__}: {exc or 'unexpected end'}") from None
    if opcode == _OP_CHUNK and not records and length > _CHUNK_MIN + 64:
        raise McapRecordError(offset, "chunk holds no readable records")
    return records, stop


def _summary(buf):
    """(schemas+channels records, chunk indexes, metadata indexes) from an intact summary section, else None."""
    n = len(buf)
    if n < 8 + _FOOTER_LEN + 8 or bytes(buf[n - 8:]) != MAGIC or buf[n - 8 - _FOOTER_LEN] != _OP_FOOTER:
        return None
    foot = n - 8 - _FOOTER_LEN
    summary_start, _, summary_crc = struct.unpack_from("<QQI", buf, foot + 9)
    if not 8 <= summary_start < foot:
        return None
    if summary_crc and zlib.crc32(bytes(buf[summary_start:n - 8 - 4])) != summary_crc:
        return None
    try:
        records, _ = _collect(buf, summary_start, foot)
    except McapRecordError:
        return None
    chunks = sorted((r for r in records if isinstance(r, ChunkIndex)), key=lambda r: r.chunk_start_offset)
    metas = sorted((r for r in records if isinstance(r, MetadataIndex)), key=lambda r: r.offset)
    defs = [r for r in records if not isinstance(r, (ChunkIndex, MetadataIndex))]
    return defs, chunks, metas


def _collect(buf, a: int, b: int) -> tuple[list, int]:
    out, o = [], a
    while o < b:
        recs, o = _parse_at(buf, o)
        out.extend(recs)
    return out, o


def _scan_for_chunk(buf, start: int) -> int | None:
    """Offset of the next top-level chunk at or after `start` that parses with a valid CRC, else None."""
    n = len(buf)
    o = start
    while True:
        o = buf.find(bytes([_OP_CHUNK]), o, n)
        if o < 0 or o + 9 + _CHUNK_MIN > n:
            return None
        (length,) = struct.unpack_from("<Q", buf, o + 1)
        if _CHUNK_MIN <= length <= n - o - 9:
            try:
                _parse_at(buf, o)
                return o
            except McapRecordError:
                pass
        o += 1


def recover(buf) -> Recovered:
    """Every readable record of an MCAP file held in `buf` (bytes or mmap), with what was lost."""
    if bytes(buf[:8]) != MAGIC:
        raise NotMcapError("no MCAP magic at the start of the file")
    summary = _summary(buf)
    if summary is not None and summary[1]:
        return _via_index(buf, *summary)
    return _linear(buf)


def _via_index(buf, defs, chunks, metas) -> Recovered:
    records = [(0, r) for r in defs]  # schemas and channels first: decodable even when their chunk is lost
    lost = []
    for m in metas:
        try:
            recs, _ = _parse_at(buf, m.offset, m.offset + m.length)
            records.extend((m.offset, r) for r in recs)
        except McapRecordError as exc:
            lost.append(LostRange(offset=m.offset, length=m.length, start_ns=None, end_ns=None, reason=f"metadata record {m.name!r}: {exc}"))
    for c in chunks:
        try:
            recs, _ = _parse_at(buf, c.chunk_start_offset, c.chunk_start_offset + c.chunk_length)
            records.extend((c.chunk_start_offset, r) for r in recs)
        except McapRecordError as exc:
            lost.append(LostRange(offset=c.chunk_start_offset, length=c.chunk_length, start_ns=c.message_start_time, end_ns=c.message_end_time,
                                  reason=f"damaged chunk ({exc})"))
    records.sort(key=lambda t: t[0])
    return Recovered(records=records, lost=lost, footer=True, stopped_at=None, used_index=True)


def _linear(buf) -> Recovered:
    records, lost = [], []
    o, n, footer, stopped = 8, len(buf), False, None
    while o < n:
        try:
            recs, nxt = _parse_at(buf, o)
        except McapRecordError as exc:
            nxt = _scan_for_chunk(buf, o + 1)
            if nxt is None:
                stopped = o
                if n - o > 8:  # more than a lost closing magic: record what could not be read
                    lost.append(LostRange(offset=o, length=None, start_ns=_last_time(records), end_ns=None, reason=f"unreadable tail ({exc})", exact_times=False))
                break
            lost.append(LostRange(offset=o, length=nxt - o, start_ns=_last_time(records), end_ns=None, reason=f"damaged record ({exc})", exact_times=False))
            o = nxt
            continue
        records.extend((o, r) for r in recs)
        o = nxt
        if any(isinstance(r, Footer) for r in recs):
            footer = True
            break
    lost = [gap if gap.length is None else  # the intact messages right after each gap bound its time range
            dataclasses.replace(gap, end_ns=next((r.log_time for off, r in records if off >= gap.offset + gap.length
                                                  and isinstance(r, Message)), None))
            for gap in lost]
    return Recovered(records=records, lost=lost, footer=footer, stopped_at=stopped, used_index=False)


def _last_time(records) -> int | None:
    for _off, r in reversed(records):
        if isinstance(r, Message):
            return r.log_time
    return None


__all__ = ["MAGIC", "LostRange", "Recovered", "recover", "Chunk"]

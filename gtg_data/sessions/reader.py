"""Read a cell session back, past damage: damaged chunks are skipped through the summary's chunk index, or
by scanning forward for the next intact chunk when there is no summary (recovery.py); the notes and `lost`
say which chunks and time ranges were lost, `complete` is False whenever anything was."""

from __future__ import annotations

import base64
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Channel, Message, Metadata, Schema
from mcap_protobuf.decoder import DecoderFactory

from gtg_data.capture.base import Capture
from gtg_data.errors import NotMcapError, SessionLogError
from gtg_data.grasp import GraspArray
from gtg_data.sessions import foxglove as fx
from gtg_data.sessions import topics
from gtg_data.sessions.recovery import recover

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class LoggedMessage:
    topic: str
    schema: str
    log_time: int
    data: object  # decoded protobuf message or JSON dict


@dataclass(frozen=True, kw_only=True)
class LoggedCandidates:
    """A decoded gtg.GraspCandidates message."""

    log_time: int
    scene: int
    attempt: int
    capture_index: int
    grasps: GraspArray
    scores: np.ndarray
    executable: np.ndarray
    scorer: str
    chosen_index: int


@dataclass(frozen=True, kw_only=True)
class SessionLog:
    path: Path
    metadata: dict[str, dict] = field(default_factory=dict)
    messages: list[LoggedMessage] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    complete: bool = False  # the footer was reached and nothing was lost
    footer: bool = False  # the footer was read (the recording was closed), even if chunks were lost
    stopped_at: int | None = None  # byte offset where reading stopped early (truncated tail), else None
    lost: list = field(default_factory=list)  # recovery.LostRange of every damaged part skipped
    file_size: int = 0

    def topic(self, name: str) -> list[LoggedMessage]:
        return [m for m in self.messages if m.topic == name]

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for m in self.messages:
            out[m.topic] = out.get(m.topic, 0) + 1
        return out

    def captures(self) -> list[Capture]:
        """Captures rebuilt from depth + (color, label, camera_info, tf) messages of the same log time."""
        by_time: dict[str, dict[int, object]] = {t: {} for t in (topics.COLOR, topics.LABEL, topics.CAMERA_INFO, topics.TF)}
        for m in self.messages:
            if m.topic in by_time:
                by_time[m.topic][m.log_time] = m.data
        caps = []
        for i, m in enumerate(self.topic(topics.DEPTH)):
            info = by_time[topics.CAMERA_INFO].get(m.log_time)
            if info is None:
                self.notes.append(f"depth image at t={m.log_time} ns has no camera_info; skipped")
                continue
            depth = fx.decode_image(m.data)
            if m.data.encoding == "16UC1":
                depth = depth.astype(np.float32) / 1000.0
            rgb = by_time[topics.COLOR].get(m.log_time)
            lab = by_time[topics.LABEL].get(m.log_time)
            tf = by_time[topics.TF].get(m.log_time)
            caps.append(Capture(
                depth=depth, rgb=None if rgb is None else fx.decode_image(rgb),
                intrinsics=np.asarray(info.K, np.float64).reshape(3, 3), timestamp_ns=m.log_time,
                frame_id=m.data.frame_id, camera_to_base=None if tf is None else fx.transform_matrix(tf), index=i,
                label=None if lab is None else fx.decode_image(lab).astype(np.int32)))
        return caps

    def candidates(self) -> list[LoggedCandidates]:
        out = []
        for m in self.topic(topics.CANDIDATES):
            d = m.data
            n = int(d["count"])
            rows = np.frombuffer(base64.b64decode(d["rows"]), "<f4").reshape(n, 17)
            out.append(LoggedCandidates(
                log_time=m.log_time, scene=int(d.get("scene", 0)), attempt=int(d.get("attempt", 0)),
                capture_index=int(d.get("capture_index", -1)), grasps=GraspArray(rows.copy()),
                scores=np.frombuffer(base64.b64decode(d["scores"]), "<f4").copy(),
                executable=np.frombuffer(base64.b64decode(d["executable"]), "u1").astype(bool),
                scorer=str(d.get("scorer", "")), chosen_index=int(d["chosen_index"])))
        return out

    def outcomes(self) -> list[dict]:
        return [m.data for m in self.topic(topics.OUTCOME)]

    def scene_summaries(self) -> list[dict]:
        return [m.data for m in self.topic(topics.SCENE_SUMMARY)]


def candidates_of_captures(captures, candidates) -> np.ndarray:
    """For each capture, the index of the candidates message planned on it, or -1 (none logged after it).

    The cell logs a capture, then its candidates: a capture belongs to the first candidates message logged
    at or after it. Matched by log time, not by the logged capture index, so a capture lost to damage does
    not shift the later ones onto the wrong candidates; `candidates` must be in log-time order."""
    times = np.array([c.log_time for c in candidates], np.int64)
    at = np.searchsorted(times, np.array([c.timestamp_ns for c in captures], np.int64), side="left")
    return np.where(at < len(times), at, -1).astype(np.int64)


def capture_of_candidates(captures, candidates) -> list[int | None]:
    """For each candidates message (log-time order), the index of the capture it was planned on, or None
    when that capture was lost (the latest capture before it belongs to an earlier candidates message)."""
    out: list[int | None] = [None] * len(candidates)
    for i, j in enumerate(candidates_of_captures(captures, candidates)):
        if j >= 0:
            out[j] = i  # the latest capture logged before candidates j
    return out


def _decode_metadata(rec: Metadata) -> dict:
    out = {}
    for k, v in rec.metadata.items():
        try:
            out[k] = json.loads(v)
        except (json.JSONDecodeError, TypeError):
            out[k] = v
    return out


def read_session(path: str | Path, *, topics_wanted: set[str] | None = None) -> SessionLog:
    """Decode every message (protobuf via mcap_protobuf, JSON via json) of a session file.

    Unknown schema/message encodings are skipped with a note; damaged chunks are skipped (recovery.py)
    and a truncated tail ends the read, each with a note naming bytes and time range; a file without the
    MCAP magic is a SessionLogError "not an MCAP file".
    """
    path = Path(path)
    if not path.is_file():
        raise SessionLogError(path, "session file not found")
    file_size = os.path.getsize(path)
    metadata: dict[str, dict] = {}
    messages: list[LoggedMessage] = []
    notes: list[str] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, object] = {}
    skipped: dict[str, int] = {}
    proto = DecoderFactory()
    with open(path, "rb") as fh:
        data = fh.read()
    try:
        got = recover(data)
    except NotMcapError as exc:
        raise SessionLogError(path, f"not an MCAP file ({exc})") from None
    for rec in (r for _off, r in got.records):
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Metadata):
            metadata[rec.name] = _decode_metadata(rec)
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            if ch is None:
                skipped["<unknown channel>"] = skipped.get("<unknown channel>", 0) + 1
                continue
            if topics_wanted is not None and ch.topic not in topics_wanted:
                continue
            schema = schemas.get(ch.schema_id)
            name = schema.name if schema else ""
            try:
                if ch.message_encoding == "json":
                    msg = json.loads(rec.data)
                else:
                    if rec.channel_id not in decoders:
                        decoders[rec.channel_id] = proto.decoder_for(ch.message_encoding, schema)
                    dec = decoders[rec.channel_id]
                    if dec is None:
                        raise ValueError(f"no decoder for message encoding {ch.message_encoding!r}, "
                                         f"schema {name!r} ({schema.encoding if schema else 'none'})")
                    msg = dec(rec.data)
            except Exception as exc:  # noqa: BLE001 - an undecodable channel is skipped, not fatal
                key = f"{ch.topic} [{name}]"
                if key not in skipped:
                    notes.append(f"skipping topic {key}: {exc}")
                skipped[key] = skipped.get(key, 0) + 1
                continue
            messages.append(LoggedMessage(topic=ch.topic, schema=name, log_time=rec.log_time, data=msg))
    for gap in got.lost:
        notes.append(gap.describe())
    if got.stopped_at is not None:
        notes.append(f"reading stopped at byte {got.stopped_at} of {file_size}; "
                         f"{len(messages)} messages before it were read")
    if got.lost and got.used_index:
        notes.append(f"{len(got.lost)} damaged chunk(s) skipped through the summary's chunk index; "
                         f"{len(messages)} messages read")
    for key, n in skipped.items():
        if n > 1:
            notes.append(f"{n} messages of {key} skipped")
    if not got.footer and got.stopped_at is None:
        notes.append("file ends without a footer (recording was cut off)")
    for note in notes:
        log.info("%s: %s", path.name, note)
    return SessionLog(path=path, metadata=metadata, messages=messages, notes=notes,
                      complete=got.footer and not got.lost, footer=got.footer, stopped_at=got.stopped_at,
                      lost=got.lost, file_size=file_size)

"""MCAP logging of cell sessions (Foxglove protobuf schemas + gtg's own JSON schemas) and reading them back.

Named gtg_data.sessions; modules here import the standard library's logging as `_logging`.
"""

from gtg_data.sessions import topics
from gtg_data.sessions.reader import (
    LoggedCandidates,
    LoggedMessage,
    SessionLog,
    SessionLogError,
    read_session,
)
from gtg_data.sessions.schemas import SCHEMA_VERSION, SCHEMAS, schema_bytes, write_schema_files
from gtg_data.sessions.writer import SessionWriter

__all__ = [
    "topics", "LoggedCandidates", "LoggedMessage", "SessionLog", "SessionLogError", "read_session",
    "SCHEMA_VERSION", "SCHEMAS", "schema_bytes", "write_schema_files", "SessionWriter",
]

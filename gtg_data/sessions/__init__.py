"""MCAP logging of cell sessions (Foxglove protobuf schemas + gtg's own JSON schemas) and reading them back."""

from gtg_data.errors import SessionLogError
from gtg_data.sessions import topics
from gtg_data.sessions.reader import LoggedCandidates, LoggedMessage, SessionLog, read_session
from gtg_data.sessions.schemas import SCHEMA_VERSION, SCHEMAS, schema_bytes, write_schema_files
from gtg_data.sessions.writer import SessionWriter

__all__ = [
    "topics", "LoggedCandidates", "LoggedMessage", "SessionLog", "SessionLogError", "read_session",
    "SCHEMA_VERSION", "SCHEMAS", "schema_bytes", "write_schema_files", "SessionWriter",
]

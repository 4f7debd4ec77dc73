"""Exceptions shared across gtg-data. Each names the file or value at fault and what is wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class GtgDataError(Exception):
    """Base class of every gtg-data error."""


class FileError(GtgDataError):
    """An error about one file (`path: problem`); the base of the errors below that name a file."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path is not None else problem)

    def __reduce__(self):  # picklable, so dask workers can send it back to the client
        return (type(self), (self.path, self.problem))


class GraspNetFormatError(FileError):
    """A file of a GraspNet-1Billion layout (real or synthesized) is missing, unreadable or malformed."""


class SchemaError(GtgDataError):
    """A document (gripper TOML, recipe, metadata) does not follow its schema in schemas/."""

    def __init__(self, source: str | Path, problem: str):
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{source}: {problem}")

    def __reduce__(self):
        return (type(self), (self.source, self.problem))


class StoreError(GtgDataError):
    """A dataset store is missing, locked, of another format version, or inconsistent."""


class DumpFormatError(GtgDataError):
    """A prediction dump file (scene_XXXX/<camera>/NNNN.npy) is malformed."""

    def __init__(self, path: str | Path, problem: str, row: int | None = None):
        self.path = Path(path)
        self.row = row
        self.problem = problem
        where = f"{path}" + (f", row {row}" if row is not None else "")
        super().__init__(f"{where}: {problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem, self.row))


class CheckpointError(FileError):
    """A checkpoint file is missing, unreadable, of another format version or another architecture."""


class SessionLogError(FileError):
    """An MCAP session file is missing, not MCAP, or lacks what a command needs."""


class NotMcapError(GtgDataError, ValueError):
    """Bytes given as an MCAP recording do not start with the MCAP magic (the reader names the file)."""


class McapRecordError(GtgDataError):
    """One record of an MCAP file is damaged: cut off, a length past the end, a bad CRC, unreadable content.

    Raised and caught inside the recovering reader (sessions/recovery.py), which skips the record and
    reports it as a lost range; `offset` is where the record starts, `problem` what is wrong with it."""

    def __init__(self, offset: int, problem: str):
        self.offset = int(offset)
        self.problem = problem
        super().__init__(problem)  # the text the lost range's reason quotes

    def __reduce__(self):
        return (type(self), (self.offset, self.problem))


class CameraError(GtgDataError):
    """A camera cannot be opened or read (names the device/package and what failed)."""


class WhereError(GtgDataError, ValueError):
    """A --where expression that does not parse, uses a forbidden construct or names an unknown column."""

    def __init__(self, expr: str, problem: str):
        self.expr, self.problem = expr, problem
        shown = expr if len(expr) <= 80 else f"{expr[:60]}... ({len(expr):,} characters)"
        super().__init__(f"--where {shown!r}: {problem}")

    def __reduce__(self):
        return (type(self), (self.expr, self.problem))


class ReachabilityError(GtgDataError):
    """A Cartesian target (or joint vector) the Delta robot cannot reach; names the arm/joint at fault."""

    def __init__(self, target, problem: str):
        self.target = np.asarray(target, np.float64)
        self.problem = problem
        super().__init__(f"target {np.round(self.target, 5).tolist()}: {problem}")

    def __reduce__(self):
        return (type(self), (self.target, self.problem))


class ObjectsError(GtgDataError):
    """Files of a user objects folder were refused; `problems` lists every one ("file: reason")."""

    def __init__(self, folder: str | Path, num_files: int, problems: list[str]):
        self.folder = Path(folder)
        self.num_files = int(num_files)
        self.problems = list(problems)
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"{self.folder}: {len(self.problems)} problem(s) with the {self.num_files} mesh file(s); "
                         f"nothing was written:\n{lines}")

    def __reduce__(self):
        return (type(self), (self.folder, self.num_files, self.problems))

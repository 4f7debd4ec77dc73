"""Exceptions shared across gtg-data. Each names the file or value at fault and what is wrong."""

from __future__ import annotations

from pathlib import Path


class GtgDataError(Exception):
    """Base class of every gtg-data error."""


class GraspNetFormatError(GtgDataError):
    """A file of a GraspNet-1Billion layout (real or synthesized) is missing, unreadable or malformed."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path is not None else problem)

    def __reduce__(self):  # picklable, so dask workers can send it back to the client
        return (type(self), (self.path, self.problem))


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

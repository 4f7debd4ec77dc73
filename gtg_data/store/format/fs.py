"""Where a store lives: a local folder (zarr LocalStore) or any fsspec URL (zarr FsspecStore), plus its JSON files."""

from __future__ import annotations

import json
import os
import shutil
import uuid
from contextlib import contextmanager
from pathlib import Path

import fsspec
import zarr.storage


def is_url(url: str) -> bool:
    return "://" in str(url) and not str(url).startswith("file://")


class StoreFS:
    """File operations of a store root, the same for local paths and fsspec URLs.

    Local paths get true atomic replacement (temp file + os.replace) and exclusive create (O_EXCL);
    on object stores a single PUT is atomic per object, so documents are written directly.
    """

    def __init__(self, url: str | os.PathLike):
        url = str(url)
        self.url = url
        if is_url(url):
            self.fs, self.root = fsspec.core.url_to_fs(url)
            self.local = False
            self.zarr_store = zarr.storage.FsspecStore.from_url(url)
        else:
            path = url[len("file://"):] if url.startswith("file://") else url
            self.root = str(Path(path).absolute())
            self.fs = fsspec.filesystem("file")
            self.local = True
            self.zarr_store = zarr.storage.LocalStore(self.root)

    def path(self, rel: str) -> str:
        return f"{self.root.rstrip('/')}/{rel}" if rel else self.root

    def exists(self, rel: str = "") -> bool:
        return os.path.exists(self.path(rel)) if self.local else self.fs.exists(self.path(rel))

    def is_empty_or_missing(self) -> bool:
        if self.local:
            return not os.path.exists(self.root) or (os.path.isdir(self.root) and not os.listdir(self.root))
        return not self.fs.exists(self.root) or not self.fs.ls(self.root, detail=False)

    def read_bytes(self, rel: str) -> bytes:
        if self.local:
            with open(self.path(rel), "rb") as fh:
                return fh.read()
        return self.fs.cat_file(self.path(rel))

    def read_json(self, rel: str):
        return json.loads(self.read_bytes(rel))

    def write_bytes(self, rel: str, data: bytes) -> None:
        """Write atomically: readers see the old or the new document, never a partial one."""
        target = self.path(rel)
        if self.local:
            os.makedirs(os.path.dirname(target), exist_ok=True)
            tmp = f"{target}.tmp-{uuid.uuid4().hex}"
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        else:
            self.fs.pipe_file(target, data)

    @contextmanager
    def write_stream(self, rel: str):
        """A binary file to write a document in pieces, replacing rel atomically when the block ends.

        The pieces go to a temporary object next to rel; only a block that ends without an exception moves
        it over rel (os.replace locally, one copy on object stores), so readers never see a partial file and
        a failure leaves rel as it was.
        """
        target = self.path(rel)
        tmp = f"{target}.tmp-{uuid.uuid4().hex}"
        if self.local:
            os.makedirs(os.path.dirname(target), exist_ok=True)
        try:
            with (open(tmp, "wb") if self.local else self.fs.open(tmp, "wb")) as fh:
                yield fh
                if self.local:
                    fh.flush()
                    os.fsync(fh.fileno())
        except BaseException:
            try:
                os.remove(tmp) if self.local else self.fs.rm(tmp)
            except (FileNotFoundError, OSError):
                pass
            raise
        if self.local:
            os.replace(tmp, target)
        else:
            self.fs.mv(tmp, target)

    def write_json(self, rel: str, obj) -> None:
        self.write_bytes(rel, json.dumps(obj, indent=2, sort_keys=True, default=str).encode())

    def create_exclusive(self, rel: str, data: bytes) -> bool:
        """Create rel only if absent; False if it already exists (atomic on local file systems)."""
        target = self.path(rel)
        if self.local:
            os.makedirs(os.path.dirname(target), exist_ok=True)
            try:
                fd = os.open(target, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                return False
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            return True
        if self.fs.exists(target):
            return False
        self.fs.pipe_file(target, data)
        return True

    def delete(self, rel: str) -> None:
        target = self.path(rel)
        if self.local:
            if os.path.isdir(target):
                shutil.rmtree(target)
            elif os.path.exists(target):
                os.remove(target)
        elif self.fs.exists(target):
            self.fs.rm(target, recursive=True)

    def listdir(self, rel: str) -> list[str]:
        """Names (not paths) in a folder of the store; [] when absent."""
        target = self.path(rel)
        if self.local:
            return sorted(os.listdir(target)) if os.path.isdir(target) else []
        if not self.fs.exists(target):
            return []
        return sorted(p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(target, detail=False))

    def open(self, rel: str, mode: str = "rb"):
        if self.local and "w" in mode:
            os.makedirs(os.path.dirname(self.path(rel)), exist_ok=True)
        return self.fs.open(self.path(rel), mode)

    def size_bytes(self, rel: str = "") -> int:
        """Bytes on disk under the root (or under rel): walks every file, so O(files) requests on object stores."""
        target = self.path(rel)
        if self.local:
            if os.path.isfile(target):
                return os.path.getsize(target)
            total = 0
            for dirpath, _dirs, files in os.walk(target):
                total += sum(os.path.getsize(os.path.join(dirpath, f)) for f in files)
            return total
        return int(self.fs.du(target)) if self.fs.exists(target) else 0

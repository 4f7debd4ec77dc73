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

from gtg_data.store.format.objectstore import (
    CONDITIONAL_PROTOCOLS,
    OBJECT_STORE_PROTOCOLS,
    PROBE_PREFIX,
    call,
    committed_upload,
    configure,
    precondition_failed,
    remove_objects,
    storage_options,
    supports_conditional_writes,
)


def is_url(url: str) -> bool:
    return "://" in str(url) and not str(url).startswith("file://")


class StoreFS:
    """File operations of a store root, the same for local paths and fsspec URLs.

    Local paths get true atomic replacement (temp file + os.replace) and exclusive create (O_EXCL). On
    object stores nothing is renamed: a single PUT is atomic per object (readers see the old or the new
    object, never part of one), a streamed document is one multipart upload that appears only when it
    completes, and exclusive create is a conditional PUT (`If-None-Match: *`) where the server supports it
    (objectstore.py; docs/store.md "Object stores").
    """

    def __init__(self, url: str | os.PathLike):
        url = str(url)
        self.url = url
        self.conditional: bool | None = None  # object stores: conditional writes supported (probed on first use)
        self.protocol = "file"
        if is_url(url):
            protocol = self.protocol = fsspec.core.split_protocol(url)[0]
            options = storage_options(protocol)
            self.fs, self.root = fsspec.core.url_to_fs(url, **options)
            self.local = False
            self.zarr_store = zarr.storage.FsspecStore.from_url(url, storage_options=options)
            configure(self.fs)
            configure(self.zarr_store.fs)
        else:
            path = url[len("file://"):] if url.startswith("file://") else url
            self.root = str(Path(path).absolute())
            self.fs = fsspec.filesystem("file")
            self.local = True
            self.zarr_store = zarr.storage.LocalStore(self.root)

    def path(self, rel: str) -> str:
        return f"{self.root.rstrip('/')}/{rel}" if rel else self.root

    def exists(self, rel: str = "") -> bool:
        if self.local:
            return os.path.exists(self.path(rel))
        return call(self.fs.exists, self.path(rel), what=self.path(rel))

    def is_empty_or_missing(self) -> bool:
        if self.local:
            return not os.path.exists(self.root) or (os.path.isdir(self.root) and not os.listdir(self.root))
        try:  # another writer's conditional-write probe (removed at once) does not make the folder non-empty
            names = self.fs.ls(self.root, detail=False) if self.fs.exists(self.root) else []
        except FileNotFoundError:  # the prefix vanished between the two calls (its only object was removed)
            return True
        return not [n for n in names if not n.rstrip("/").rsplit("/", 1)[-1].startswith(PROBE_PREFIX)]

    def read_bytes(self, rel: str) -> bytes:
        if self.local:
            with open(self.path(rel), "rb") as fh:
                return fh.read()
        return call(self.fs.cat_file, self.path(rel), what=self.path(rel))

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
            call(self.fs.pipe_file, target, data, what=target)

    def write_files(self, files: dict[str, bytes]) -> None:
        """Write many new files (relative paths -> bytes), e.g. a unit's encoded arrays: locally plain writes into
        their folders; elsewhere one PUT per file, concurrently. Not atomic per file: for files nothing reads
        before a later commit (a unit's files, which its manifest entry makes visible)."""
        if self.local:
            made = set()
            for rel, data in files.items():
                target = self.path(rel)
                folder = os.path.dirname(target)
                if folder not in made:
                    os.makedirs(folder, exist_ok=True)
                    made.add(folder)
                with open(target, "wb") as fh:
                    fh.write(data)
            return
        if files:
            call(self.fs.pipe, {self.path(rel): data for rel, data in files.items()},
                 what=f"{self.url} ({len(files)} files under {os.path.commonpath(list(files))})")

    @contextmanager
    def write_stream(self, rel: str):
        """A binary file to write a document in pieces, replacing rel atomically when the block ends.

        Locally the pieces go to a temporary file next to rel that os.replace moves over rel when the block
        ends without an exception. On an object store there is no rename: the pieces are the parts of one
        upload to rel itself, which the server makes visible only when the upload completes, at the end of
        the block (objectstore.committed_upload); an exception aborts the upload. (Other fsspec file systems,
        e.g. memory://, get a temporary file and a move.) Either way readers never see a partial file, and a
        failure leaves rel as it was.
        """
        target = self.path(rel)
        if self.object_store:
            with committed_upload(self.fs, target) as fh:
                yield fh
            return
        tmp = f"{target}.tmp-{uuid.uuid4().hex}"  # local disk, and file systems that show a file as it is written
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
            except OSError:
                pass
            raise
        if self.local:
            os.replace(tmp, target)
        else:
            self.fs.mv(tmp, target)

    def write_json(self, rel: str, obj) -> None:
        self.write_bytes(rel, json.dumps(obj, indent=2, sort_keys=True, default=str).encode())

    def create_exclusive(self, rel: str, data: bytes) -> bool:
        """Create rel only if absent; False if it already exists.

        Atomic on local file systems (O_EXCL) and on object stores with conditional writes (a PUT with
        `If-None-Match: *`: of two creators exactly one succeeds). On an object store without them it is a
        check then a PUT, and two creators may both succeed: `self.conditional` is False then and the lock
        reads its file back (docs/store.md, "Object stores")."""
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
        if self.conditional_writes():
            try:
                call(self.fs.pipe_file, target, data, mode="create", what=target)
            except FileExistsError:
                return False
            return True
        if self.fs.exists(target):
            return False
        call(self.fs.pipe_file, target, data, what=target)
        return True

    def conditional_writes(self) -> bool:
        """Whether writes here can be conditional (If-None-Match / If-Match): S3 servers that honour them
        (probed once per server); never for local disks (they have O_EXCL) or in-memory file systems."""
        if self.local or self.protocol not in CONDITIONAL_PROTOCOLS:
            return False
        if self.conditional is None:
            self.conditional = supports_conditional_writes(self.fs, self.path(PROBE_PREFIX))
        return self.conditional

    @property
    def object_store(self) -> bool:
        """A remote object store (S3, GCS, Azure): no rename, listings and writes of other processes."""
        return not self.local and self.protocol in OBJECT_STORE_PROTOCOLS

    def etag(self, rel: str) -> str | None:
        """An object's ETag (object stores), None when it is absent: the version a conditional write names."""
        try:
            return str(call(self.fs.info, self.path(rel), what=self.path(rel)).get("ETag") or "") or None
        except FileNotFoundError:
            return None

    def replace_if(self, rel: str, data: bytes, etag: str) -> str | None:
        """Object stores with conditional writes: PUT rel only if it is still the version `etag`
        (`If-Match`); returns the new version's ETag, None when rel was changed or removed meanwhile."""
        try:
            out = call(self.fs.pipe_file, self.path(rel), data, IfMatch=etag, what=self.path(rel))
        except (FileNotFoundError, FileExistsError):
            return None
        except OSError as exc:
            if precondition_failed(exc):
                return None
            raise
        return (out or {}).get("ETag") or self.etag(rel)

    def delete(self, rel: str) -> None:
        target = self.path(rel)
        if self.local:
            if os.path.isdir(target):
                shutil.rmtree(target)
            elif os.path.exists(target):
                os.remove(target)
        else:
            remove_objects(self.fs, target)

    def listdir(self, rel: str) -> list[str]:
        """Names (not paths) in a folder of the store; [] when absent."""
        target = self.path(rel)
        if self.local:
            return sorted(os.listdir(target)) if os.path.isdir(target) else []
        try:
            found = call(self.fs.ls, target, detail=False, what=target)
        except FileNotFoundError:
            return []
        return sorted(p.rstrip("/").rsplit("/", 1)[-1] for p in found)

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
        found = call(self.fs.find, target, detail=True, what=target)  # sizes from the listing: no HEAD per file
        return int(sum(int(v.get("size") or 0) for v in found.values()))

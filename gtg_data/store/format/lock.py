"""lock.json: one live writer run per store, with heartbeat, stale-lock detection and take-over."""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
import uuid
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

from gtg_data.errors import StoreError
from gtg_data.store.format.layout import LOCK_FILE

if TYPE_CHECKING:  # annotations only: the pipeline config reads STALE_AFTER_S without zarr (fs imports it)
    from gtg_data.store.format.fs import StoreFS

log = logging.getLogger(__name__)

_LOCK_BYTES = 1024  # lock.json is padded to this size (JSON allows trailing blanks)
UNCONDITIONAL_SETTLE_S = 2.0  # object stores without conditional writes: wait before reading the lock back
STALE_AFTER_S = 300.0  # a lock without heartbeat for this long is stale (and may be taken over); one value for all


@dataclass(frozen=True, kw_only=True)
class LockInfo:
    """Contents of lock.json (times are UNIX seconds so staleness needs no time-zone parsing)."""

    host: str
    pid: int
    run_id: str
    started: float
    heartbeat: float

    def describe(self) -> str:
        age = time.time() - self.heartbeat
        return (f"run {self.run_id} (host {self.host}, pid {self.pid}, started "
                f"{time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(self.started))} UTC, last heartbeat {age:.0f} s ago)")


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def read_lock(fs: StoreFS) -> LockInfo | None:
    """The current lock, or None; an unreadable lock file counts as a lock of an unknown run."""
    if not fs.exists(LOCK_FILE):
        return None
    try:
        d = json.loads(fs.read_bytes(LOCK_FILE))
        return LockInfo(host=str(d["host"]), pid=int(d["pid"]), run_id=str(d["run_id"]), started=float(d["started"]),
                        heartbeat=float(d["heartbeat"]))
    except FileNotFoundError:
        return None
    except (ValueError, KeyError, TypeError):
        return LockInfo(host="?", pid=-1, run_id="unreadable-lock", started=0.0, heartbeat=0.0)


def holder_alive(lock: LockInfo, *, stale_after_s: float = STALE_AFTER_S) -> tuple[bool, str]:
    """Whether the lock's writer may still be running: on this host its process exists (whatever the heartbeat
    says: a busy writer may beat late); on another host its heartbeat is fresh (no older than stale_after_s)."""
    age = time.time() - lock.heartbeat
    if lock.host == socket.gethostname() and lock.pid > 0:
        if pid_alive(lock.pid):
            return True, f"process {lock.pid} on this host is running"
        return False, f"process {lock.pid} on this host is gone"
    if age <= stale_after_s:
        return True, f"its heartbeat is {age:.0f} s old (fresh: <= {stale_after_s:.0f} s)"
    return False, f"no heartbeat for {age:.0f} s (> {stale_after_s:.0f} s)"


def is_stale(lock: LockInfo, stale_after_s: float) -> tuple[bool, str]:
    """Stale when its process is gone (same host) or its heartbeat is older than stale_after_s."""
    if lock.host == socket.gethostname() and lock.pid > 0 and not pid_alive(lock.pid):
        return True, f"process {lock.pid} on this host is gone"
    age = time.time() - lock.heartbeat
    if age > stale_after_s:
        return True, f"no heartbeat for {age:.0f} s (> {stale_after_s:.0f} s)"
    return False, ""


class StoreLock:
    """The lock of one writer run: acquire (refuse a live holder, take over a stale one), heartbeat, release."""

    def __init__(self, fs: StoreFS, *, run_id: str | None = None, stale_after_s: float = STALE_AFTER_S,
                 heartbeat_s: float = 30.0):
        self.fs = fs
        self.run_id = run_id or uuid.uuid4().hex[:12]
        self.stale_after_s = stale_after_s
        self.heartbeat_s = heartbeat_s
        self.info: LockInfo | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.lost: str | None = None  # why this run no longer holds the lock (set by a heartbeat or a check)
        self._etag: str | None = None  # object stores with conditional writes: the version of lock.json we wrote

    def _payload(self) -> bytes:
        """lock.json's bytes, padded to a fixed size so a heartbeat rewrites them in place (see heartbeat)."""
        return json.dumps(asdict(self.info), indent=2).encode().ljust(_LOCK_BYTES)

    def acquire(self, *, heartbeat: bool = True) -> LockInfo:
        now = time.time()
        self.lost = None
        self.info = LockInfo(host=socket.gethostname(), pid=os.getpid(), run_id=self.run_id, started=now, heartbeat=now)
        for _ in range(3):
            if self.fs.create_exclusive(LOCK_FILE, self._payload()):
                break
            held_etag = self.fs.etag(LOCK_FILE) if self._conditional() else None  # the version read next
            held = read_lock(self.fs)
            if held is None:
                continue  # released meanwhile: retry the exclusive create
            if held.run_id == self.run_id:
                break
            stale, why = is_stale(held, self.stale_after_s)
            if not stale:
                raise StoreError(f"store {self.fs.url} is locked by a live writer: {held.describe()}; wait for it "
                                 f"to finish, or if it is dead run `gtg-data info {self.fs.url} --break-lock`")
            log.warning("taking over the stale lock of %s on %s: %s", held.describe(), self.fs.url, why)
            if self._conditional():  # only if lock.json is still the stale version read: one taker wins
                if held_etag is None or self.fs.replace_if(LOCK_FILE, self._payload(), held_etag) is None:
                    continue
            else:
                self.fs.write_bytes(LOCK_FILE, self._payload())
            break
        else:
            raise StoreError(f"could not acquire the lock of {self.fs.url} (contended)")
        if self.fs.object_store and not self._conditional():
            time.sleep(UNCONDITIONAL_SETTLE_S)  # without conditional writes: a rival's PUT lands meanwhile
        held = read_lock(self.fs)
        if held is None or held.run_id != self.run_id:  # lost a take-over race
            raise StoreError(f"store {self.fs.url} was locked by another writer meanwhile: "
                             f"{held.describe() if held else 'unknown'}")
        if self._conditional():
            self._etag = self.fs.etag(LOCK_FILE)
        if heartbeat and self.heartbeat_s > 0:
            self._stop.clear()
            self._thread = threading.Thread(target=self._beat, name="gtg-store-heartbeat", daemon=True)
            self._thread.start()
        return self.info

    def _conditional(self) -> bool:
        """Object stores: whether lock.json is written with conditional PUTs (probed once per server)."""
        return self.fs.conditional_writes()

    def _beat(self):
        while not self._stop.wait(self.heartbeat_s):
            try:
                self.heartbeat()
            except StoreError as exc:  # the lock is gone or taken: this run commits nothing more
                log.error("%s; this run stops before its next commit", exc)
                return
            except Exception as exc:  # a failed heartbeat (I/O) must not kill the run; staleness will tell
                log.warning("lock heartbeat on %s failed: %s", self.fs.url, exc)

    def heartbeat(self) -> None:
        """Refresh the heartbeat; StoreError if the lock was removed or another run has taken it.

        On a local disk the file is rewritten in place through a descriptor opened without O_CREAT, after
        checking its run id through that same descriptor: a lock removed (or replaced by a take-over, a new
        file) meanwhile is never brought back, as a check-then-replace could."""
        if not self.fs.local:
            self.check()
            self.info = replace(self.info, heartbeat=time.time())
            if self._conditional() and self._etag:  # only over our own version: a removed or taken lock stays so
                etag = self.fs.replace_if(LOCK_FILE, self._payload(), self._etag)
                if etag is None:
                    self.lost = None
                    self.check()  # records who holds it now and raises
                    self.lost = f"lost the lock of {self.fs.url}"
                    raise StoreError(self.lost)
                self._etag = etag
            else:
                self.fs.write_bytes(LOCK_FILE, self._payload())
            return
        if self.lost is not None:
            raise StoreError(self.lost)
        try:
            fd = os.open(self.fs.path(LOCK_FILE), os.O_RDWR)
        except FileNotFoundError:
            self.check()  # gone: records why and raises
            raise
        try:
            try:
                held = json.loads(os.pread(fd, 1 << 16, 0))
            except ValueError:
                held = {}
            if held.get("run_id") != self.run_id:
                self.check()  # taken: records why and raises
                self.lost = f"lost the lock of {self.fs.url}"
                raise StoreError(self.lost)
            self.info = replace(self.info, heartbeat=time.time())
            os.pwrite(fd, self._payload(), 0)
        finally:
            os.close(fd)

    def check(self) -> None:
        """StoreError when this run no longer holds lock.json (removed, or taken by another run); once lost, the
        lock stays lost for this run (a writer must not resume beside whoever broke it)."""
        if self.lost is None:
            held = read_lock(self.fs)
            if held is None or held.run_id != self.run_id:
                self.lost = (f"lost the lock of {self.fs.url}: now held by "
                             f"{held.describe() if held else 'nobody (lock.json was removed)'}")
        if self.lost is not None:
            raise StoreError(self.lost)

    def release(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        held = read_lock(self.fs)
        if held is not None and held.run_id == self.run_id:
            self.fs.delete(LOCK_FILE)
        self.info = None


def break_lock(fs: StoreFS, *, force: bool = False, stale_after_s: float = STALE_AFTER_S) -> LockInfo | None:
    """Remove lock.json of a dead writer; returns what was removed (None: no lock).

    A holder that may be alive (this host: its process exists; another host: a heartbeat no older than
    stale_after_s) is refused with a StoreError unless `force`: its run would go on writing beside the next
    one. (A writer that finds its lock broken stops before its next commit.)"""
    held = read_lock(fs)
    if held is None:
        return None
    alive, why = holder_alive(held, stale_after_s=stale_after_s)
    if alive and not force:
        raise StoreError(f"{fs.url}: refusing to break the lock of a live writer, {held.describe()}: {why}; stop "
                         "that run first, or pass --force if you know it is dead")
    fs.delete(LOCK_FILE)
    return held

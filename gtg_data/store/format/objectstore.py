"""What a store needs from an object store (S3 and alike), in one place (docs/store.md, "Object stores").

- `storage_options(protocol)`: the fsspec options every store file system of that protocol gets: no cached
  listings (a listing must show what other processes wrote: workers' journal markers, a rival's lock), the
  environment's endpoint as an explicit option (fsspec caches one instance per endpoint, not a stale one), and
  bounded retries with exponential back-off on throttling, transient 5xx and connection errors (botocore's
  "standard" retry mode, `max_attempts`; s3fs's own `retries` on top). fsspec's configuration of the
  protocol (`fsspec.config.conf`, e.g. the `FSSPEC_S3` environment variable) overrides the retry numbers;
  the listings cache stays off.
- `supports_conditional_writes(fs, probe)`: whether the server honours `If-None-Match: *` on PUT (AWS S3
  since 2024, MinIO, moto; probed once per server by creating one object twice).
- `committed_upload(fs, path)`: a file whose bytes become the object only when the block ends without an
  exception (one PUT, or a multipart upload completed at the end); an exception aborts it. S3 never shows
  a partial object, so this replaces the temporary file + rename of local disks.
- `call(fn, ...)`: a request through s3fs whose failure after the retries is an OSError naming the path
  (botocore's connection errors are not OSErrors), so the store's callers see one kind of I/O failure.
"""

from __future__ import annotations

import logging
import os
import uuid
from contextlib import contextmanager

import fsspec

log = logging.getLogger(__name__)
logging.getLogger("botocore.configprovider").setLevel(logging.WARNING)  # one INFO line per client otherwise

RETRY_ATTEMPTS = 5  # botocore attempts per request (throttling, 500/502/503/504, connection errors)
CLIENT_RETRIES = 2  # s3fs's attempts around those (timeouts, broken connections)
CONNECT_TIMEOUT_S = 10.0
READ_TIMEOUT_S = 60.0
OBJECT_STORE_PROTOCOLS = ("s3", "s3a", "gs", "gcs", "abfs", "az")  # no rename; other processes' writes
CONDITIONAL_PROTOCOLS = ("s3", "s3a")  # s3fs writes with If-None-Match (mode="create") and If-Match
PROBE_PREFIX = "_gtg_probe"  # the conditional-write probe object's name prefix (removed at once)

_S3 = {"max_concurrency": 1,  # 1: a whole-object read is one GET (no size HEAD)
       "config_kwargs": {"retries": {"max_attempts": RETRY_ATTEMPTS, "mode": "standard"},
                         "connect_timeout": CONNECT_TIMEOUT_S, "read_timeout": READ_TIMEOUT_S}}
_DEFAULTS = {"s3": _S3, "s3a": _S3}
_FORCED = {p: {"use_listings_cache": False} for p in ("s3", "s3a")}  # other processes write: list afresh
_conditional_cache: dict[tuple, bool] = {}


def storage_options(protocol: str) -> dict:
    """fsspec options of a store's file system for `protocol` ({} for protocols without object-store needs)."""
    if protocol not in _DEFAULTS:
        return {}
    user = dict(fsspec.config.conf.get(protocol, {}))
    out = {**_DEFAULTS[protocol], **user, **_FORCED[protocol]}
    if "config_kwargs" in user:  # the user's botocore config wins key by key over ours
        out["config_kwargs"] = {**_DEFAULTS[protocol]["config_kwargs"], **user["config_kwargs"]}
    endpoint = os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL")
    if endpoint and "endpoint_url" not in out and "endpoint_url" not in out.get("client_kwargs", {}):
        out["endpoint_url"] = endpoint  # explicit, so fsspec's instance cache keeps one client per endpoint
    return out


def configure(fs) -> None:
    """Settings that are attributes rather than options (s3fs's `retries`), set on a store's file system."""
    if type(fs).__module__.startswith("s3fs"):
        fs.retries = CLIENT_RETRIES


def precondition_failed(exc: BaseException) -> bool:
    """Whether an s3fs error is HTTP 412 (a conditional write whose condition did not hold)."""
    text = str(exc)
    return "PreconditionFailed" in text or "412" in text or "pre-conditions" in text


_PLAIN_OS_ERRORS = (FileNotFoundError, FileExistsError, PermissionError, IsADirectoryError, NotADirectoryError)


def call(fn, *args, what: str = "", **kwargs):
    """fn(*args, **kwargs) where every failure after the retries is an OSError naming `what`: botocore's
    connection errors (not OSErrors) are wrapped, s3fs's translated server errors get the name;
    FileNotFoundError, FileExistsError and permission errors pass as they are."""
    try:
        return fn(*args, **kwargs)
    except _PLAIN_OS_ERRORS:
        raise
    except OSError as exc:  # s3fs's translation of a server error after the retries: name the object
        if what and what not in str(exc):
            raise OSError(exc.errno, f"{what}: {exc.strerror or exc}") from exc
        raise
    except Exception as exc:
        if type(exc).__module__.split(".")[0] in ("botocore", "aiobotocore", "aiohttp", "s3fs"):
            raise OSError(f"{what or 'object store request'}: {type(exc).__name__}: {exc}") from exc
        raise


def supports_conditional_writes(fs, probe_dir: str) -> bool:
    """Create one probe object twice with `If-None-Match: *`: True when the second PUT is refused.

    Cached per file-system class, endpoint and bucket; the probe object is removed. A server that rejects
    the header outright (an error other than 412) counts as not supporting it."""
    bucket = probe_dir.split("/", 1)[0]
    endpoint = str(getattr(fs, "endpoint_url", None) or (getattr(fs, "client_kwargs", None) or {}).get("endpoint_url")
                   or os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL") or "")
    key = (type(fs).__name__, endpoint, bucket)
    if key in _conditional_cache:
        return _conditional_cache[key]
    path = f"{probe_dir.rstrip('/')}-{uuid.uuid4().hex}"
    supported = False
    try:
        call(fs.pipe_file, path, b"probe", mode="create", what=path)
        try:
            call(fs.pipe_file, path, b"probe", mode="create", what=path)
        except FileExistsError:
            supported = True
    except (OSError, TypeError, ValueError) as exc:
        if precondition_failed(exc):
            supported = True
        else:
            log.warning("conditional writes unavailable on %s (%s): the lock falls back to write-and-read-back",
                        probe_dir, exc)
    finally:
        try:
            call(fs.rm_file, path, what=path)
        except OSError:
            pass
    if not supported:
        log.warning("the object store of %s ignores If-None-Match: two writers starting at the same moment "
                    "may both take the lock (docs/store.md, Object stores)", probe_dir)
    _conditional_cache[key] = supported
    return supported


@contextmanager
def committed_upload(fs, path: str):
    """A binary file writing the object `path`, visible only once the block ends without an exception."""
    fh = call(fs.open, path, "wb", what=path)
    try:
        yield fh
    except BaseException:
        try:
            fh.discard()  # aborts a started multipart upload; a small file was never sent
        except Exception as exc:  # an abandoned upload is never visible; the bucket's lifecycle removes it
            log.warning("could not abort the upload of %s: %s", path, exc)
        fh.forced = True  # close() must not flush (and so commit) what was written
        fh.buffer = None
        fh.closed = True
        raise
    call(fh.close, what=path)


def remove_objects(fs, path: str) -> None:
    """Delete the object `path` or every object under the prefix `path`; nothing there is not an error
    (one listing and one bulk delete, no existence check first)."""
    found = call(fs.find, path, what=path)
    if found:
        call(fs.rm, found, what=path)

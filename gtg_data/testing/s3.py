"""A real S3 API on 127.0.0.1 for the tests, the benchmarks and `make s3-demo`: moto's server, counted.

`S3Server()` serves moto's S3 backend over HTTP on a free loopback port (werkzeug, threaded, as moto's
`ThreadedMotoServer`), wrapped in a WSGI layer that counts every request by operation (`GET`, `PUT`,
`LIST`, `HEAD`, `DELETE`, `POST`, ...), so request figures include the dask workers' requests (other
processes). `stop()` / `start()` take the HTTP side down and up again on the same port while moto's
objects stay in memory: an S3 outage without data loss. `server.env()` is the environment a client
process needs (endpoint, test credentials, region); `with server.environ():` sets it in this process.

    python -m gtg_data.testing.s3 --port-file PORTFILE [--bucket NAME]   # serve until SIGTERM

Needs the `s3` and dev extras (s3fs, moto[server]); `s3_available()` says whether they are installed.
"""

from __future__ import annotations

import argparse
import os
import signal
import threading
import time
import uuid
from collections import Counter
from contextlib import contextmanager
from urllib.parse import parse_qs

ACCESS_KEY = "testing"  # moto accepts any credentials; these are not secrets
SECRET_KEY = "testing"
REGION = "us-east-1"


def s3_available() -> bool:
    """Whether s3fs (the `s3` extra) and moto's server (dev extra) can be imported."""
    try:
        import moto.moto_server.werkzeug_app  # noqa: F401
        import s3fs  # noqa: F401
    except ImportError:
        return False
    return True


def operation(environ: dict) -> str:
    """The S3 operation of a request, by method and query: LIST (GET on a bucket), GET, PUT, HEAD, ..."""
    method = environ.get("REQUEST_METHOD", "?")
    path = environ.get("PATH_INFO", "/").lstrip("/")
    query = parse_qs(environ.get("QUERY_STRING", ""), keep_blank_values=True)
    has_key = "/" in path and path.split("/", 1)[1] != ""
    if method == "GET" and not has_key:
        return "LIST"
    if method == "POST" and "delete" in query:
        return "DELETE_MANY"
    if method == "POST" and ("uploads" in query or "uploadId" in query):
        return "MULTIPART"
    if method == "PUT" and "uploadId" in query:
        return "PUT_PART"
    if method == "PUT" and environ.get("HTTP_X_AMZ_COPY_SOURCE"):
        return "COPY"
    return method


class _Counting:
    """WSGI middleware: counts requests by operation (thread-safe), optionally failing some on purpose."""

    def __init__(self, app):
        self.app = app
        self.counts: Counter = Counter()
        self.lock = threading.Lock()
        self.fail_next: list[int] = []  # HTTP statuses to answer the next requests with (transient faults)
        self.hook = None  # fn(op, environ) called before each request is served (fault injection)

    def __call__(self, environ, start_response):
        op = operation(environ)
        hook = self.hook
        if hook is not None:
            hook(op, environ)
        with self.lock:
            self.counts[op] += 1
            status = self.fail_next.pop(0) if self.fail_next else None
        if status is not None:
            code = {503: "SlowDown", 500: "InternalError"}.get(status, "ServiceUnavailable")
            body = (f'<?xml version="1.0" encoding="UTF-8"?><Error><Code>{code}</Code>'
                    f"<Message>injected fault</Message><RequestId>x</RequestId></Error>").encode()
            start_response(f"{status} {code}", [("Content-Type", "application/xml"),
                                                 ("Content-Length", str(len(body)))])
            return [body]
        return self.app(environ, start_response)


def client_pid(remote_port: int | str) -> int | None:
    """The pid of the local process whose TCP connection to the server uses `remote_port` (psutil)."""
    import psutil

    port = int(remote_port)
    for c in psutil.net_connections(kind="tcp"):
        if c.laddr and c.laddr.port == port and c.pid:
            return int(c.pid)
    return None


def _quiet_handler():
    """moto's request handler without werkzeug's one log line per request."""
    from moto.moto_server.werkzeug_app import MotoRequestHandler

    class Quiet(MotoRequestHandler):
        def log_request(self, *args, **kwargs):
            pass

    return Quiet


class S3Server:
    """moto's S3 on http://127.0.0.1:PORT with request counts; start() on construction unless start=False."""

    def __init__(self, port: int = 0, *, start: bool = True):
        from moto.moto_server.werkzeug_app import DomainDispatcherApplication, create_backend_app

        self.port = port
        self._app = _Counting(DomainDispatcherApplication(create_backend_app))
        self._server = None
        self._thread: threading.Thread | None = None
        if start:
            self.start()

    @property
    def endpoint(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def running(self) -> bool:
        return self._server is not None

    def start(self) -> None:
        """Serve (again) on self.port (a free port chosen at the first start when it is 0)."""
        from werkzeug.serving import make_server

        if self._server is not None:
            return
        self._server = make_server("127.0.0.1", self.port, self._app, threaded=True,
                                   request_handler=_quiet_handler())
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(target=self._server.serve_forever, name="gtg-s3-server", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop answering (connections are refused); the objects stay, start() serves them again."""
        if self._server is None:
            return
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=10)
        self._server = None
        self._thread = None

    # -- requests ------------------------------------------------------------------------------------
    @property
    def counts(self) -> Counter:
        with self._app.lock:
            return Counter(self._app.counts)

    def reset_counts(self) -> None:
        with self._app.lock:
            self._app.counts.clear()

    def fail_next(self, *statuses: int) -> None:
        """Answer the next len(statuses) requests with these HTTP statuses (e.g. 503 SlowDown, 500)."""
        with self._app.lock:
            self._app.fail_next.extend(statuses)

    def clear_faults(self) -> None:
        """Forget injected faults that were not used up, and the request hook."""
        with self._app.lock:
            self._app.fail_next.clear()
        self._app.hook = None

    def on_request(self, hook) -> None:
        """Call hook(op, environ) before serving each request (from the server's threads; None: no hook).
        environ["PATH_INFO"] is /bucket/key, environ["REMOTE_PORT"] the client's port (see client_pid)."""
        self._app.hook = hook

    def outage(self, seconds: float) -> None:
        """Stop serving now and serve again after `seconds`, without blocking (callable from a hook)."""
        def run():
            self.stop()
            time.sleep(seconds)
            self.start()

        threading.Thread(target=run, name="gtg-s3-outage", daemon=True).start()

    # -- clients -------------------------------------------------------------------------------------
    def env(self) -> dict[str, str]:
        """Environment of a client process (gtg-data, a dask worker): endpoint, test credentials, region."""
        return {"AWS_ENDPOINT_URL": self.endpoint, "AWS_ENDPOINT_URL_S3": self.endpoint,
                "AWS_ACCESS_KEY_ID": ACCESS_KEY, "AWS_SECRET_ACCESS_KEY": SECRET_KEY,
                "AWS_DEFAULT_REGION": REGION, "AWS_EC2_METADATA_DISABLED": "true"}

    @contextmanager
    def environ(self):
        """Set env() in this process for the block (restoring the old values after)."""
        old = {k: os.environ.get(k) for k in self.env()}
        os.environ.update(self.env())
        try:
            yield self
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def client(self):
        """A boto3 S3 client of this server (bucket set-up, raw object inspection)."""
        import boto3

        return boto3.client("s3", endpoint_url=self.endpoint, aws_access_key_id=ACCESS_KEY,
                            aws_secret_access_key=SECRET_KEY, region_name=REGION)

    def make_bucket(self, name: str | None = None) -> str:
        """Create a bucket (a fresh unique name by default) and return its name."""
        name = name or f"gtg-{uuid.uuid4().hex[:12]}"
        self.client().create_bucket(Bucket=name)
        return name

    def filesystem(self):
        """An s3fs file system of this server that caches nothing (listings, instances)."""
        import s3fs

        return s3fs.S3FileSystem(key=ACCESS_KEY, secret=SECRET_KEY, endpoint_url=self.endpoint,
                                 use_listings_cache=False, skip_instance_cache=True)

    def __enter__(self) -> S3Server:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def main(argv=None) -> int:
    """Serve until SIGTERM/SIGINT; write the port to --port-file once listening (for scripts)."""
    p = argparse.ArgumentParser(prog="python -m gtg_data.testing.s3", description=main.__doc__)
    p.add_argument("--port", type=int, default=0, help="port (0: a free one)")
    p.add_argument("--port-file", help="write the port here once the server listens")
    p.add_argument("--bucket", action="append", default=[], help="create this bucket (repeatable)")
    args = p.parse_args(argv)
    server = S3Server(args.port)
    for b in args.bucket:
        server.make_bucket(b)
    if args.port_file:
        tmp = f"{args.port_file}.tmp"
        with open(tmp, "w") as fh:
            fh.write(f"{server.port}\n")
        os.replace(tmp, args.port_file)
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    done.wait()
    server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

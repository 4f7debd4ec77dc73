"""The store on a real S3 API: moto's server on 127.0.0.1 (gtg_data.testing.s3), reached through s3fs.

What the object-store semantics of docs/store.md rest on is checked against the server itself (exclusive
create by `If-None-Match: *`, listing after another client's write, an outage that keeps the objects), then
the store: a round trip equal to the same store on local disk, the lock taken by exactly one of two
writers, a damaged object named by the integrity checks, and the retries on throttling. Skipped without
the `s3` extra (s3fs) and moto's server (dev extra).
"""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.testing.s3 import s3_available

pytestmark = pytest.mark.skipif(not s3_available(), reason="needs the s3 extra (s3fs) and moto[server]")


@pytest.fixture(scope="module")
def server():
    from gtg_data.testing.s3 import S3Server

    with S3Server() as srv:
        yield srv


@pytest.fixture
def s3(server, monkeypatch):
    """The server with its client environment set in this process (and inherited by subprocesses)."""
    for k, v in server.env().items():
        monkeypatch.setenv(k, v)
    server.reset_counts()
    return server


@pytest.fixture
def bucket(s3):
    name = s3.make_bucket()
    s3.reset_counts()
    return name


# ----------------------------------------------------------------------- what the server offers


def test_conditional_create_is_exclusive_on_the_server(s3, bucket):
    fs = s3.filesystem()
    fs.pipe_file(f"{bucket}/lock.json", b"first", mode="create")
    with pytest.raises(FileExistsError):
        fs.pipe_file(f"{bucket}/lock.json", b"second", mode="create")
    assert fs.cat_file(f"{bucket}/lock.json") == b"first"
    counts = s3.counts
    assert counts["PUT"] == 2 and counts["GET"] >= 1


def test_listing_after_another_clients_write(s3, bucket):
    """The server lists an object right after another client wrote it; a caching s3fs instance does not,
    which is why the store's file system caches no listings."""
    import s3fs

    reader = s3fs.S3FileSystem(skip_instance_cache=True)  # s3fs's default: listings cached
    plain = s3.filesystem()
    reader.pipe_file(f"{bucket}/changes/a", b"")
    assert reader.ls(f"{bucket}/changes", detail=False) == [f"{bucket}/changes/a"]
    plain.pipe_file(f"{bucket}/changes/b", b"")
    assert reader.ls(f"{bucket}/changes", detail=False) == [f"{bucket}/changes/a"]  # stale cache
    assert sorted(plain.ls(f"{bucket}/changes", detail=False)) == [f"{bucket}/changes/a", f"{bucket}/changes/b"]


def test_an_outage_keeps_the_objects(s3, bucket):
    fs = s3.filesystem()
    fs.pipe_file(f"{bucket}/x", b"kept")
    s3.stop()
    try:
        with pytest.raises(Exception, match="Could not connect"):
            s3fs_quick(s3).cat_file(f"{bucket}/x")
    finally:
        s3.start()
    assert fs.cat_file(f"{bucket}/x") == b"kept"


def s3fs_quick(server):
    """An s3fs file system that gives up at once (no retries): for asserting an outage quickly."""
    import s3fs

    fs = s3fs.S3FileSystem(endpoint_url=server.endpoint, skip_instance_cache=True, use_listings_cache=False,
                           config_kwargs={"retries": {"max_attempts": 1, "mode": "standard"}})
    fs.retries = 1
    return fs


# ----------------------------------------------------------------------- the store on the server


def test_store_round_trip_equals_local_disk(s3, bucket, tmp_path):
    from gtg_data.testing.graphs import write_random_store
    from gtg_data.testing.pipeline import store_content_hash

    url = f"s3://{bucket}/store.zarr"
    remote = write_random_store(url, units=3, per_unit=50, finalize=True)
    local = write_random_store(tmp_path / "local.zarr", units=3, per_unit=50, finalize=True)
    assert [u.key for u in remote.units] == [u.key for u in local.units]
    assert remote.num_graphs == local.num_graphs == 150
    np.testing.assert_array_equal(remote.column("score"), local.column("score"))
    assert remote.read_rows(40, 120).equals(local.read_rows(40, 120))
    assert store_content_hash(url) == store_content_hash(tmp_path / "local.zarr")
    assert s3.counts["PUT"] > 0  # it really went through the server

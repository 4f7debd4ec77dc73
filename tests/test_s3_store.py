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
    remote = write_random_store(url, units=2, per_unit=40, finalize=True)
    local = write_random_store(tmp_path / "local.zarr", units=2, per_unit=40, finalize=True)
    assert [u.key for u in remote.units] == [u.key for u in local.units]
    assert remote.num_graphs == local.num_graphs == 80
    np.testing.assert_array_equal(remote.column("score"), local.column("score"))
    assert remote.read_rows(30, 70).equals(local.read_rows(30, 70))
    assert store_content_hash(url) == store_content_hash(tmp_path / "local.zarr")
    assert s3.counts["PUT"] > 0  # it really went through the server


@pytest.fixture
def small_store(s3, bucket):
    """A finalized 3-unit store on the server: (url, store)."""
    from gtg_data.testing.graphs import write_random_store

    url = f"s3://{bucket}/store.zarr"
    return url, write_random_store(url, units=3, per_unit=40, finalize=True)


def test_a_damaged_object_is_named_by_the_integrity_checks(s3, bucket, small_store):
    from gtg_data.errors import StoreError
    from gtg_data.store import open_store
    from gtg_data.store.tools.verify import verify_store

    url, store = small_store
    key = "s0001_kinect_f0000"
    client = s3.client()
    listed = client.list_objects_v2(Bucket=bucket, Prefix=f"store.zarr/units/{key}/graphs/node_xyz/c/")
    obj = sorted(o["Key"] for o in listed["Contents"])[0]
    raw = bytearray(client.get_object(Bucket=bucket, Key=obj)["Body"].read())
    raw[20] ^= 0x5A  # chunk data, not the shard index
    client.put_object(Bucket=bucket, Key=obj, Body=bytes(raw))
    with pytest.raises(StoreError) as err:
        open_store(url).read_graphs(key)
    msg = str(err.value)
    assert key in msg and "node_xyz" in msg and "checksum" in msg and "\n" not in msg
    report = verify_store(url, show_progress=False)
    assert [v.key for v in report.damaged] == [key]
    assert report.damaged[0].problems[0].array == "graphs/node_xyz"
    assert obj.split("store.zarr/", 1)[1] in report.damaged[0].problems[0].file


def test_the_lock_is_a_conditional_create_and_a_second_writer_is_refused(s3, bucket):
    from gtg_data.errors import StoreError
    from gtg_data.store import StoreWriter

    url = f"s3://{bucket}/store.zarr"
    first = StoreWriter(url, source={"root": "", "kind": "synthetic"})
    first.acquire_lock()
    try:
        assert first.fs.conditional_writes()  # moto honours If-None-Match: the exclusive path is used
        second = StoreWriter(url)
        with pytest.raises(StoreError, match="locked by a live writer"):
            second.acquire_lock()
    finally:
        first.release_lock()
    second.acquire_lock()  # free again
    second.release_lock()


def test_a_heartbeat_never_brings_back_a_broken_lock(s3, bucket):
    """The heartbeat rewrites lock.json only over the version it wrote (If-Match): once the lock was broken
    and taken by another run, the first run's heartbeat fails and the lock stays the new holder's."""
    from gtg_data.errors import StoreError
    from gtg_data.store import StoreWriter

    url = f"s3://{bucket}/store.zarr"
    w = StoreWriter(url, source={"root": "", "kind": "synthetic"})
    w.acquire_lock(heartbeat=False)
    fs = s3.filesystem()
    lock = f"{bucket}/store.zarr/lock.json"
    other = fs.cat_file(lock).replace(w.run_id.encode(), b"x" * len(w.run_id))
    fs.pipe_file(lock, other)  # another run took it
    with pytest.raises(StoreError, match="lost the lock"):
        w._lock.heartbeat()
    assert fs.cat_file(lock) == other


def test_throttling_and_transient_errors_are_retried(s3, bucket, monkeypatch):
    import fsspec

    from gtg_data.store.format import objectstore
    from gtg_data.store.format.fs import StoreFS

    fs = StoreFS(f"s3://{bucket}/store.zarr")
    fs.write_bytes("a.json", b"{}")
    s3.reset_counts()
    s3.fail_next(503, 500)  # SlowDown, then InternalError: both retried with back-off
    assert fs.read_bytes("a.json") == b"{}"
    assert s3.counts["GET"] == 3
    # bounded: botocore's attempts (here 2, from fsspec's configuration) times s3fs's, then an OSError naming it
    monkeypatch.setitem(fsspec.config.conf, "s3", {"config_kwargs": {"retries": {"max_attempts": 2}}})
    fs = StoreFS(f"s3://{bucket}/other.zarr")
    fs.write_bytes("a.json", b"{}")
    s3.reset_counts()
    s3.fail_next(*[503] * 20)
    with pytest.raises(OSError, match="other.zarr/a.json"):
        fs.read_bytes("a.json")
    assert 2 <= s3.counts["GET"] <= 2 * objectstore.CLIENT_RETRIES ** 2  # gave up long before 20 faults
    s3.clear_faults()


def test_loader_first_epoch_from_s3_equals_local_disk(s3, bucket, tmp_path):
    """The round-cache build's concurrent readers (16 on an object store) give the serial local batches."""
    import torch

    from gtg_data.loader import GraphStream, LoaderConfig
    from gtg_data.store import StoreLayout
    from gtg_data.testing.graphs import write_random_store

    layout = StoreLayout(graph_chunk=32, graph_shard=128, node_chunk=1024, node_shard=4096)
    remote = write_random_store(f"s3://{bucket}/store.zarr", units=2, per_unit=80, layout=layout)
    local = write_random_store(tmp_path / "s.zarr", units=2, per_unit=80, layout=layout)
    cfg = dict(num_collision=50, num_low_quality=30, batch_size=16, block_graphs=32, shuffle_buffer=64)
    s3.reset_counts()
    got = list(GraphStream(remote, config=LoaderConfig(**cfg), seed=3))
    assert s3.counts["GET"] > 0
    ref = list(GraphStream(local, config=LoaderConfig(**cfg, prefetch=False), seed=3))
    assert len(got) == len(ref) > 1
    for a, b in zip(got, ref):
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)

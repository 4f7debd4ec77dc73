"""No Arrow work outlives a verb: the store's Parquet reads of `info` and `view` never hand Arrow a Python
file object or an fsspec file system. Such a read (pq.read_table on io.BytesIO, a dataset on a wrapped fsspec
file system) leaves futures on Arrow's I/O threads that drop Python-backed buffers after the call returned;
when that races interpreter exit the process aborts with "terminate called without an active exception"
(exit 134) after its clean output (gtg_data/store/format/parquet_bytes.py)."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from gtg_data.cli.main import main
from gtg_data.store.format.parquet_bytes import read_parquet_bytes
from gtg_data.testing.graphs import write_random_store


def _python_backed(source) -> bool:
    return not isinstance(source, (str, pa.NativeFile, pa.Buffer)) or isinstance(source, pa.PythonFile)


def test_info_and_view_read_parquet_without_python_backed_buffers(tmp_path, monkeypatch, capsys):
    store = tmp_path / "s.zarr"
    write_random_store(store, units=2, per_unit=30, finalize=True)
    offending = []
    read_table, dataset, parquet_file = pq.read_table, ds.dataset, pq.ParquetFile.__init__

    def spy_read_table(source, *a, **k):
        if _python_backed(source):
            offending.append(f"pq.read_table({type(source).__name__})")
        return read_table(source, *a, **k)

    def spy_dataset(source, *a, filesystem=None, **k):
        if filesystem is not None and (not isinstance(filesystem, pafs.FileSystem)
                                       or isinstance(filesystem, pafs.PyFileSystem)):
            offending.append(f"ds.dataset(filesystem={type(filesystem).__name__})")
        return dataset(source, *a, filesystem=filesystem, **k)

    def spy_parquet_file(self, source, *a, pre_buffer=False, **k):
        if _python_backed(source):
            offending.append(f"pq.ParquetFile({type(source).__name__})")
        return parquet_file(self, source, *a, pre_buffer=pre_buffer, **k)

    monkeypatch.setattr(pq, "read_table", spy_read_table)
    monkeypatch.setattr(ds, "dataset", spy_dataset)
    monkeypatch.setattr(pq.ParquetFile, "__init__", spy_parquet_file)
    assert main(["info", str(store)]) == 0
    (store / "stats.json").unlink()  # stale statistics: info streams manifest.parquet (iter_catalog)
    assert main(["info", str(store)]) == 0
    assert main(["view", str(store), "--unit", "0/kinect/0", "--no-graphs", "--out", str(tmp_path / "v.mcap")]) == 0
    assert "graphs" in capsys.readouterr().out
    from gtg_data.store import open_store

    assert open_store(str(store)).index().num_rows == 60  # the index scan (a dataset on index/) too
    assert offending == []


def test_read_parquet_bytes_matches_read_table_and_names_a_missing_column():
    import io

    import pytest

    t = pa.table({"a": [1, 2, 3], "b": ["x", "y", "z"]}, metadata={b"k": b"v"})
    buf = io.BytesIO()
    pq.write_table(t, buf, compression="zstd")
    data = buf.getvalue()
    assert read_parquet_bytes(data).equals(t) and read_parquet_bytes(data).schema.metadata[b"k"] == b"v"
    assert read_parquet_bytes(data, columns=["b"]).column_names == ["b"]
    with pytest.raises(KeyError, match="'c'"):
        read_parquet_bytes(data, columns=["c"])
    with pytest.raises(pa.ArrowInvalid):
        read_parquet_bytes(data[:20])

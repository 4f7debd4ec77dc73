"""Parquet reads that leave no work behind in Arrow's thread pools when they return.

`pq.read_table` on a Python file object (io.BytesIO, an fsspec file) scans through pyarrow.dataset: its
read-ahead and pre-buffer futures can complete on Arrow's I/O threads after the call has returned, and the
last of them drops buffers that wrap Python objects (arrow::py::PyBuffer), whose destructor takes the GIL.
If that happens while the interpreter finalizes, CPython ends the I/O thread inside PyGILState_Ensure with
pthread_exit; the forced unwind meets a noexcept destructor and libstdc++ calls std::terminate: the verb's
clean output, then "terminate called without an active exception" and exit 134 (about 1 run in 20 of
`gtg-data info` or `view`, which exit right after such a read).

Here the file's bytes are copied into Arrow-owned memory and read synchronously with ParquetFile (no
dataset scan, no pre-buffer cache): no buffer refers to a Python object and nothing is pending on return.
"""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq


def arrow_owned(data) -> pa.Buffer:
    """A copy of `data` (bytes-like) in memory Arrow allocated itself (no Python object behind it)."""
    out = pa.BufferOutputStream()
    out.write(data)
    return out.getvalue()


def read_parquet_bytes(data, *, columns=None) -> pa.Table:
    """The table of a Parquet file's bytes (only `columns` when given; KeyError naming an absent one)."""
    f = pq.ParquetFile(pa.BufferReader(arrow_owned(data)), pre_buffer=False,
                       page_checksum_verification=True)  # the store writes page checksums (format 2.2)
    if columns is not None:
        missing = [c for c in columns if c not in f.schema_arrow.names]
        if missing:
            raise KeyError(f"no column(s) {missing} in the file (has {f.schema_arrow.names})")
        columns = list(columns)
    return f.read(columns=columns)

"""The gtg-data dataset store (schemas/store.md): zarr v3, one sharded CSR group per unit, manifest commits,
Parquet index, stats and versioned metadata.

Three layers, each importing only the layers listed before it:

- `store.format`: the on-disk format, one module per kind of file: `fs` (file access at any fsspec URL),
  `layout` (unit keys and every path), `meta` (gtg_meta.json), `manifest` (the per-unit commit records
  manifest/<key>.json and manifest.parquet), `changes` (the changes/ journal), `partials` (a unit's index
  part and partial stats), `columns` (the loader's columns/ segments), `integrity` (per-file checksums),
  `lock` (lock.json), `arrays` (the unit arrays' zarr codecs and writes), `parquet_bytes`.
- `store.engine`: what runs a write or a read: `writer` (a unit's commit), `finalize` (journal -> the
  store-wide files), `reader` (`Store`) with `shards` (its direct shard decoder), `index` (stats, the
  Parquet dataset), `rebuild` (a unit's index part and stats recomputed from its arrays).
- `store.tools`: the whole-store verbs: `verify`, `repair`, `migrate`, `summary` (`gtg-data info`).

Plotting lives in gtg_data.plots: the store imports no matplotlib. Users import the names below from
`gtg_data.store`.
"""

from __future__ import annotations

import importlib

# the names load on first use (PEP 562): a light submodule (store.format.layout, whose unit keys the pipeline
# config and predict use) imports without the engine's zarr
_WHERE = {"Store": "engine.reader", "UnitInfo": "engine.reader", "open_store": "engine.reader",
          "StoreWriter": "engine.writer", "CAMERAS": "format.layout", "FORMAT_VERSION": "format.layout",
          "LABEL_COLUMNS": "format.layout", "PROVENANCE_COLUMNS": "format.layout", "SOURCES": "format.layout",
          "StoreLayout": "format.layout", "UnitSpec": "format.layout", "unit_key": "format.layout",
          "break_lock": "format.lock", "read_lock": "format.lock", "StoreMeta": "format.meta"}

__all__ = [
    "StoreWriter", "Store", "open_store", "StoreMeta", "UnitInfo", "UnitSpec", "unit_key", "StoreLayout",
    "FORMAT_VERSION", "CAMERAS", "SOURCES", "LABEL_COLUMNS", "PROVENANCE_COLUMNS", "break_lock", "read_lock",
]


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'gtg_data.store' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"gtg_data.store.{_WHERE[name]}"), name)
    globals()[name] = value  # later lookups (and monkeypatching) see a plain module attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

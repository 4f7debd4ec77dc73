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

from gtg_data.store.engine.reader import Store, UnitInfo, open_store
from gtg_data.store.engine.writer import StoreWriter
from gtg_data.store.format.layout import (
    CAMERAS,
    FORMAT_VERSION,
    LABEL_COLUMNS,
    PROVENANCE_COLUMNS,
    SOURCES,
    StoreLayout,
    UnitSpec,
    unit_key,
)
from gtg_data.store.format.lock import break_lock, read_lock
from gtg_data.store.format.meta import StoreMeta

__all__ = [
    "StoreWriter", "Store", "open_store", "StoreMeta", "UnitInfo", "UnitSpec", "unit_key", "StoreLayout",
    "FORMAT_VERSION", "CAMERAS", "SOURCES", "LABEL_COLUMNS", "PROVENANCE_COLUMNS", "break_lock", "read_lock",
]

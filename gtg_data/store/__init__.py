"""The gtg-data dataset store (schemas/store.md): zarr v3, one sharded CSR group per unit, manifest commits,
Parquet index, stats and versioned metadata."""

from gtg_data.store.layout import (
    CAMERAS,
    FORMAT_VERSION,
    LABEL_COLUMNS,
    PROVENANCE_COLUMNS,
    SOURCES,
    StoreLayout,
    UnitSpec,
    unit_key,
)
from gtg_data.store.lock import break_lock, read_lock
from gtg_data.store.meta import StoreMeta
from gtg_data.store.reader import Store, UnitInfo, open_store
from gtg_data.store.writer import StoreWriter

__all__ = [
    "StoreWriter", "Store", "open_store", "StoreMeta", "UnitInfo", "UnitSpec", "unit_key", "StoreLayout",
    "FORMAT_VERSION", "CAMERAS", "SOURCES", "LABEL_COLUMNS", "PROVENANCE_COLUMNS", "break_lock", "read_lock",
]

"""The store's engines, built on store.format: the writer (one unit's commit), finalize (folding the
journal into the store-wide files), the reader (`Store`, with its direct shard decoder) and the index
(stats, the Parquet dataset). Imports store.format, never store.tools."""

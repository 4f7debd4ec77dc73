"""Seeded synthetic factories shared by the tests and the benchmarks (the library itself never uses them).

- `gtg_data.testing.graphs`: random CSR graphs, store units, in-memory and zarr stores, torch_single_thread.
- `gtg_data.testing.scenes`: hand-made labelling scenes (a box on the table) and grasps from directions.
- `gtg_data.testing.pipeline`: fast fake pipeline stages (importable by dask workers), fake roots and
  recipes, and a content hash of a store.
- `gtg_data.testing.roots`: a hand-built two-box GraspNet root with dense labels (the mismatch analysis).
- `gtg_data.testing.sessions`: a small MCAP cell session written through SessionWriter.

Everything is a pure function of its seed, so tests can assert exact values.
"""

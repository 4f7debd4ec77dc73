"""A tiny generator of format 1.0 stores, as gtg-data 0.1 wrote them (for the migration tests).

Format 1.0 (schemas/store.md history): the same unit arrays as 2.0, one manifest/<key>.json per unit
without partial stats, one index.parquet with a gid column rebuilt by every finalize, stats.json,
gtg_meta.json and root attributes at format_version "1.0"; no index/, manifest.parquet, changes/ or
columns/. Written explicitly here (not through today's StoreWriter), so the migration is tested against
the old layout itself; the file tree matches a store written by gtg-data 0.1's own writer.
"""

from __future__ import annotations

import socket

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import zarr

from gtg_data.cameras import CAMERAS
from gtg_data.store.format.arrays import content_hash, write_arrays
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import (
    CANDIDATE_COLUMNS,
    LABEL_COLUMNS,
    PROVENANCE_COLUMNS,
    StoreLayout,
    UnitSpec,
)
from gtg_data.store.format.meta import StoreMeta
from gtg_data.store.format.partials import SCORE_BIN_EDGES

V1 = "1.0"


def _classes(cls):
    c = np.bincount(np.asarray(cls, np.int64).clip(0), minlength=3)
    return {"collision": int(c[0]), "low_quality": int(c[1]), "feasible": int(c[2])}


def write_v1_store(url, units: dict, layout: StoreLayout, failed=()) -> None:
    """units: {(scene, camera, frame): (grasps, provenance, labels, graphs)} as gtg_data.testing.graphs.random_unit."""
    fs = StoreFS(url)
    meta = StoreMeta(source={"root": "/data/graspnet", "kind": "real"}, pipeline_config={"graphs": {"k": 5}},
                     layout=layout.__dict__.copy())
    meta.format_version = V1
    root = zarr.open_group(store=fs.zarr_store, mode="a")
    root.attrs.update({"gtg_format": "gtg-data-store", "format_version": V1})
    zarr.open_group(store=fs.zarr_store, path="units", mode="a")
    entries, rows = {}, []
    for unit, (grasps, prov, labels, graphs) in units.items():
        spec = UnitSpec.parse(unit)
        n = len(grasps)
        cand = {"scene": np.full(n, spec.scene, np.int16), "frame": np.full(n, spec.frame, np.int16),
                "camera": np.full(n, spec.camera_code, np.uint8)}
        for name in PROVENANCE_COLUMNS:
            dtype, fill = CANDIDATE_COLUMNS[name]
            cand[name] = np.asarray(prov[name]).astype(dtype) if name in prov else np.full(n, fill, dtype)
        lab = {name: np.asarray(labels[name]).astype(dt) for name, dt in LABEL_COLUMNS.items()}
        g = {"node_xyz": graphs.node_xyz, "node_region": graphs.node_region, "nbr": graphs.nbr,
             "node_ptr": graphs.node_ptr, "n_inside": graphs.n_inside}
        base = f"units/{spec.key}"
        lh = content_hash(lab)
        specs = [(f"{base}/graphs/{k}", g[k], layout.node_chunk, layout.node_shard) for k in ("node_xyz", "node_region", "nbr")]
        specs += [(f"{base}/graphs/{k}", g[k], layout.graph_chunk, layout.graph_shard) for k in ("node_ptr", "n_inside")]
        cand_arrays = {"grasp": grasps.array, **cand}
        specs += [(f"{base}/candidates/{k}", a, layout.graph_chunk, layout.graph_shard) for k, a in cand_arrays.items()]
        specs += [(f"{base}/labels/{lh}/{k}", a, layout.graph_chunk, layout.graph_shard) for k, a in lab.items()]
        write_arrays(fs.zarr_store, specs, layout)
        entries[spec] = {
            "key": spec.key, "scene": spec.scene, "camera": spec.camera, "frame": spec.frame, "status": "committed",
            "format_version": V1, "num_graphs": n, "num_nodes": int(graphs.node_ptr[-1]),
            "candidate_hash": content_hash({**g, **{f"c_{k}": v for k, v in cand_arrays.items()}}), "label_hash": lh,
            "config_hashes": {"graphs": "abc"}, "timings": {"graphs_s": 0.5}, "class_counts": _classes(lab["cls"]),
            "error": None, "traceback": None, "written": "2026-12-01T00:00:00+00:00", "relabelled": None,
            "host": socket.gethostname(), "pid": 1, "run_id": None, "code_version": "0.1.0", "extra_columns": {},
        }
        rows.append((spec, lab, cand, graphs))
    for unit in failed:
        spec = UnitSpec.parse(unit)
        entries[spec] = {**next(iter(entries.values())), "key": spec.key, "scene": spec.scene, "camera": spec.camera,
                         "frame": spec.frame, "status": "failed", "num_graphs": 0, "num_nodes": 0,
                         "candidate_hash": None, "label_hash": None, "error": "RuntimeError: no points",
                         "traceback": "Traceback ...", "class_counts": _classes([])}
    for e in entries.values():
        fs.write_json(f"manifest/{e['key']}.json", e)
    # 1.0 finalize: index.parquet over every unit in global order, stats.json, counts
    rows.sort(key=lambda r: r[0])
    parts, start = [], 0
    for spec, lab, cand, graphs in rows:
        n = len(lab["cls"])
        ptr = graphs.node_ptr
        parts.append(pa.table({
            "gid": np.arange(start, start + n, dtype=np.int64), "unit": pa.array([spec.key] * n, pa.string()),
            "row": np.arange(n, dtype=np.int32), "scene": cand["scene"], "frame": cand["frame"],
            "camera": cand["camera"], "object_id": lab["object_id"], "cls": lab["cls"], "score": lab["score"],
            "mu_min": lab["mu_min"], "source": cand["source"], "node_start": ptr[:-1].astype(np.int64),
            "num_nodes": np.diff(ptr).astype(np.int16), "n_inside": graphs.n_inside.astype(np.int16)}))
        start += n
    table = pa.concat_tables(parts)
    table = table.set_column(1, "unit", table.column("unit").dictionary_encode())
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd")
    fs.write_bytes("index.parquet", buf.getvalue().to_pybytes())
    cam, cls, score = (table.column(c).to_numpy() for c in ("camera", "cls", "score"))
    nodes = table.column("num_nodes").to_numpy().astype(np.int64)
    n_in = table.column("n_inside").to_numpy().astype(np.int64)
    stats = {
        "units": {"committed": len(rows), "failed": len(failed)}, "graphs": len(cls),
        "class_counts": {"all": _classes(cls), **{c: _classes(cls[cam == i]) for i, c in enumerate(CAMERAS)}},
        "source_counts": {s: int((table.column("source").to_numpy() == i).sum()) for i, s in enumerate(("raw", "inpainted"))},
        "score_histogram": {"bin_edges": SCORE_BIN_EDGES.tolist(),
                            **{c: np.histogram(score[cam == i], SCORE_BIN_EDGES)[0].tolist() for i, c in enumerate(CAMERAS)}},
        "nodes_per_graph": {"total": int(nodes.sum()), "min": int(nodes.min()), "max": int(nodes.max()),
                            "mean": float(nodes.mean()), "mean_inside": float(n_in.mean()),
                            "mean_outside": float((nodes - n_in).mean()), "empty_graphs": int((nodes == 0).sum()),
                            "histogram": np.bincount(nodes, minlength=141).tolist()},
    }
    fs.write_json("stats.json", stats)
    meta.counts = {"units_committed": len(rows), "units_failed": len(failed), "graphs": len(cls), "nodes": int(nodes.sum())}
    meta.class_counts = _classes(cls)
    meta.finalized = "2026-12-01T00:00:00+00:00"
    fs.write_bytes("gtg_meta.json", meta.to_json().encode())

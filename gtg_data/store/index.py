"""index.parquet (one row per candidate, for pandas/polars/DuckDB) and stats.json of a store."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gtg_data.cameras import CAMERAS
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.progress import progress
from gtg_data.store.fs import StoreFS
from gtg_data.store.layout import INDEX_FILE, SOURCES

INDEX_COLUMNS = ("gid", "unit", "row", "scene", "frame", "camera", "object_id", "cls", "score", "mu_min",
                 "source", "node_start", "num_nodes", "n_inside")
# score histogram: bins of 0.05 centred on -1.0, -0.95, ..., 1.0, so the -1 and -0.5 spikes get their own bin
SCORE_BIN_EDGES = np.round(np.linspace(-1.025, 1.025, 42), 3)


def build_index(store, show_progress: bool = True) -> pa.Table:
    """One row per committed candidate, in global graph order."""
    parts = []
    for u in progress(store.units, total=len(store.units), desc="index", disable=None if show_progress else True,
                      unit="unit"):
        if not u.num_graphs:
            continue
        c = store.read_columns(u.key, ["scene", "frame", "camera", "object_id", "cls", "score", "mu_min", "source",
                                       "n_inside"])
        ptr = store.node_ptr(u.key)
        n = u.num_graphs
        parts.append(pa.table({
            "gid": pa.array(np.arange(u.row_start, u.row_start + n, dtype=np.int64)),
            "unit": pa.array(np.full(n, u.key, dtype=object), pa.string()),
            "row": pa.array(np.arange(n, dtype=np.int32)),
            "scene": c["scene"], "frame": c["frame"], "camera": c["camera"], "object_id": c["object_id"],
            "cls": c["cls"], "score": c["score"], "mu_min": c["mu_min"], "source": c["source"],
            "node_start": pa.array(ptr[:-1].astype(np.int64)),
            "num_nodes": pa.array(np.diff(ptr).astype(np.int16)),
            "n_inside": c["n_inside"],
        }))
    if not parts:
        return pa.table({name: pa.array([], t) for name, t in _empty_types().items()})
    table = pa.concat_tables(parts)
    return table.set_column(1, "unit", pc.dictionary_encode(table.column("unit")))


def _empty_types() -> dict:
    return {"gid": pa.int64(), "unit": pa.dictionary(pa.int32(), pa.string()), "row": pa.int32(), "scene": pa.int16(),
            "frame": pa.int16(), "camera": pa.uint8(), "object_id": pa.int32(), "cls": pa.int8(),
            "score": pa.float32(), "mu_min": pa.float32(), "source": pa.uint8(), "node_start": pa.int64(),
            "num_nodes": pa.int16(), "n_inside": pa.int16()}


def write_index(fs: StoreFS, table: pa.Table) -> None:
    """Write index.parquet (to a temporary name first on local disks, then renamed into place)."""
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd")
    fs.write_bytes(INDEX_FILE, buf.getvalue().to_pybytes())


def build_stats(store, table: pa.Table) -> dict:
    """Class counts per camera, score histogram per camera, nodes-per-graph statistics, unit counts."""
    cam = table.column("camera").to_numpy()
    cls = table.column("cls").to_numpy()
    score = table.column("score").to_numpy()
    src = table.column("source").to_numpy()
    nodes = table.column("num_nodes").to_numpy().astype(np.int64)
    n_in = table.column("n_inside").to_numpy().astype(np.int64)
    manifest = store.manifest()

    def class_counts(mask):
        c = np.bincount(cls[mask].astype(np.int64).clip(0), minlength=len(CLASS_NAMES))
        return {name: int(c[code]) for code, name in CLASS_NAMES.items()}

    everything = np.ones(len(cls), bool)
    max_nodes = store.meta.graph["max_nodes"]
    return {
        "units": {"committed": sum(e["status"] == "committed" for e in manifest.values()),
                  "failed": sum(e["status"] == "failed" for e in manifest.values())},
        "graphs": int(len(cls)),
        "class_counts": {"all": class_counts(everything),
                         **{name: class_counts(cam == code) for code, name in enumerate(CAMERAS)}},
        "source_counts": {name: int((src == code).sum()) for code, name in enumerate(SOURCES)},
        "score_histogram": {
            "bin_edges": SCORE_BIN_EDGES.tolist(),
            **{name: np.histogram(score[cam == code], SCORE_BIN_EDGES)[0].astype(int).tolist()
               for code, name in enumerate(CAMERAS)},
        },
        "nodes_per_graph": {
            "total": int(nodes.sum()),
            "min": int(nodes.min()) if len(nodes) else 0,
            "max": int(nodes.max()) if len(nodes) else 0,
            "mean": float(nodes.mean()) if len(nodes) else 0.0,
            "mean_inside": float(n_in.mean()) if len(nodes) else 0.0,
            "mean_outside": float((nodes - n_in).mean()) if len(nodes) else 0.0,
            "empty_graphs": int((nodes == 0).sum()),
            "histogram": np.bincount(nodes, minlength=max_nodes + 1).astype(int).tolist(),
        },
    }


def plot_score_histogram(stats: dict, out_png, title: str = "Score distribution per camera") -> None:
    """PNG of the score histogram per camera with log counts (paper fig:data_hist)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hist = stats["score_histogram"]
    edges = np.asarray(hist["bin_edges"])
    labels = {"kinect": "Kinect", "realsense": "RealSense"}
    fig, ax = plt.subplots(figsize=(7, 4))
    top = 1.0
    for i, name in enumerate(CAMERAS):
        counts = np.asarray(hist.get(name, np.zeros(len(edges) - 1)), float)
        top = max(top, counts.max(initial=0))
        ax.stairs(counts, edges, label=labels.get(name, name), fill=True, alpha=0.35, color=f"C{i}")
        ax.stairs(counts, edges, linewidth=1.2, color=f"C{i}")
    ax.set_ylim(0.8, top * 2)
    ax.set_yscale("log")
    ax.set_xlim(-1.1, 1.1)
    ax.set_xlabel("grasp score (-1 collision, -0.5 low quality, 0..1 feasible)")
    ax.set_ylabel("number of grasps (log)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)

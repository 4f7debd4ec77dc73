"""Store layout: unit keys, every path of the store (the one place a path is spelled), the column schema of
every per-candidate array, chunking config (schemas/store.md)."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from gtg_data.cameras import CAMERAS  # camera code in the store = position (0 kinect, 1 realsense)
from gtg_data.formats import STORE

FORMAT_NAME = STORE.name  # magic in gtg_meta.json and the root group's attributes (gtg_data/formats.py)
FORMAT_VERSION = STORE.version  # MAJOR.MINOR; a MAJOR mismatch refuses to open (schemas/store.md)
MIGRATE_COMMAND = "gtg-data migrate STORE"  # the verb that converts a store of another format (docs/store.md)
META_FILE = "gtg_meta.json"
LOCK_FILE = "lock.json"
STATS_FILE = "stats.json"
MANIFEST_DIR = "manifest"  # manifest/<key>.json: per-unit commit records, the source of truth
COMPACT_MANIFEST = "manifest.parquet"  # all commit records as of the last finalize (one object to open)
CHANGES_DIR = "changes"  # changes/<key>@<nonce>: units touched since the last finalize (the journal)
INDEX_DIR = "index"  # index/camera=<camera>/scene=<scene>/part-<key>.parquet: hive-partitioned index rows
SEGMENTS_DIR = "columns"  # columns/camera=<camera>/scene=<scene>.parquet: cls + score per partition (loader)
UNITS_GROUP = "units"  # units/<key>/: one zarr group per unit, with the sub-groups below
GRAPHS_GROUP = "graphs"  # units/<key>/graphs/<array>: the CSR graph arrays
CANDIDATES_GROUP = "candidates"  # units/<key>/candidates/<column>: per-candidate arrays
LABELS_GROUP = "labels"  # units/<key>/labels/<label_hash>/<column>: one versioned sub-group per labelling
GRAPH_ARRAYS = ("node_xyz", "node_region", "nbr", "node_ptr", "n_inside")  # graphs/: node arrays, then per-graph
V1_INDEX_FILE = "index.parquet"  # format 1.x: one index file rebuilt by every finalize (gtg-data migrate removes it)

SOURCES = ("raw", "inpainted")  # source code = position (candidate cloud, gpg.md §11)

# per-candidate columns: name -> (dtype, fill value used when a provenance key is absent)
CANDIDATE_COLUMNS: dict[str, tuple[str, object]] = {
    "scene": ("int16", None),
    "frame": ("int16", None),
    "camera": ("uint8", None),
    "source": ("uint8", 0),
    "sample_index": ("int32", -1),
    "orientation_index": ("int16", -1),
    "antipodal_half": ("bool", False),
    "antipodal_full": ("bool", False),
    "gpg_width_raw": ("float32", np.nan),
    "object_width": ("float32", np.nan),
}
PROVENANCE_COLUMNS = tuple(k for k in CANDIDATE_COLUMNS if k not in ("scene", "frame", "camera"))
LABEL_COLUMNS: dict[str, str] = {
    "score": "float32",
    "cls": "int8",
    "mu_min": "float32",
    "object_id": "int32",
    "collision": "bool",
    "empty": "bool",
    "part": "int8",
}
RESERVED_NAMES = frozenset({"grasp", *CANDIDATE_COLUMNS, *LABEL_COLUMNS, "num_nodes", "n_inside", "node_ptr",
                            "node_xyz", "node_region", "nbr"})
GRAPH_NODE_ARRAYS = ("node_xyz", "node_region", "nbr")
GRAPH_ROW_ARRAYS = ("n_inside",)  # plus node_ptr (N + 1 rows)

_KEY_RE = re.compile(rf"^s(\d{{4}})_({'|'.join(CAMERAS)})_f(\d{{4}})$")


@dataclass(frozen=True, order=True)
class UnitSpec:
    """One unit of work and storage: a scene x camera x frame. Orders canonically (scene, camera, frame)."""

    scene: int
    camera: str
    frame: int

    def __post_init__(self):
        if self.camera not in CAMERAS:
            raise ValueError(f"unit camera must be one of {CAMERAS}, got {self.camera!r}")
        if not (0 <= int(self.scene) <= 9999 and 0 <= int(self.frame) <= 9999):
            raise ValueError(f"unit scene/frame must be in 0..9999, got scene {self.scene}, frame {self.frame}")

    @property
    def key(self) -> str:
        return f"s{int(self.scene):04d}_{self.camera}_f{int(self.frame):04d}"

    @property
    def camera_code(self) -> int:
        return CAMERAS.index(self.camera)

    @classmethod
    def parse(cls, unit) -> UnitSpec:
        """A UnitSpec from a key 's0000_kinect_f0000', a (scene, camera, frame) tuple or a UnitSpec."""
        if isinstance(unit, UnitSpec):
            return unit
        if isinstance(unit, str):
            m = _KEY_RE.match(unit)
            if not m:
                raise ValueError(f"unit key {unit!r} is not of the form s0000_kinect_f0000")
            return cls(int(m.group(1)), m.group(2), int(m.group(3)))
        if isinstance(unit, (tuple, list)) and len(unit) == 3:
            return cls(int(unit[0]), str(unit[1]), int(unit[2]))
        raise ValueError(f"cannot read a unit from {unit!r}: give a key, a (scene, camera, frame) tuple or a UnitSpec")


def partition_dir(scene: int, camera: str) -> str:
    """Hive partition folder of a (camera, scene), relative to index/ or columns/: camera=kinect/scene=0003."""
    return f"camera={camera}/scene={int(scene):04d}"


def index_part_path(unit) -> str:
    """index/camera=<camera>/scene=<scene>/part-<key>.parquet of a unit."""
    spec = UnitSpec.parse(unit)
    return f"{INDEX_DIR}/{partition_dir(spec.scene, spec.camera)}/part-{spec.key}.parquet"


def manifest_path(key: str) -> str:
    """manifest/<key>.json: a unit's commit record."""
    return f"{MANIFEST_DIR}/{key}.json"


def unit_path(key: str, rel: str = "") -> str:
    """units/<key>, the unit's zarr group, or units/<key>/<rel> for a path inside it (rel from graph_array,
    candidate_array, label_group or label_array)."""
    return f"{UNITS_GROUP}/{key}/{rel}" if rel else f"{UNITS_GROUP}/{key}"


def graph_array(name: str) -> str:
    """graphs/<name> inside a unit group (node_xyz, node_region, nbr, node_ptr, n_inside)."""
    return f"{GRAPHS_GROUP}/{name}"


def candidate_array(name: str) -> str:
    """candidates/<name> inside a unit group (grasp, the CANDIDATE_COLUMNS, extra provenance columns)."""
    return f"{CANDIDATES_GROUP}/{name}"


def label_group(label_hash: str) -> str:
    """labels/<label_hash> inside a unit group: the sub-group of one labelling."""
    return f"{LABELS_GROUP}/{label_hash}"


def label_array(label_hash: str, name: str) -> str:
    """labels/<label_hash>/<name> inside a unit group (the LABEL_COLUMNS)."""
    return f"{label_group(label_hash)}/{name}"


def segment_path(scene: int, camera: str) -> str:
    """columns/camera=<camera>/scene=<scene>.parquet: the loader's cls/score segment of one partition."""
    return f"{SEGMENTS_DIR}/camera={camera}/scene={int(scene):04d}.parquet"


def unit_key(scene: int, camera: str, frame: int) -> str:
    """Canonical key of a unit, e.g. s0100_kinect_f0007."""
    return UnitSpec(scene, camera, frame).key


@dataclass(frozen=True, kw_only=True)
class StoreLayout:
    """Chunking and compression of a new store (recorded in gtg_meta.json; readers follow the file)."""

    node_chunk: int = 8192  # nodes per chunk of node arrays (~58 graphs of 140; design.md measurement)
    node_shard: int = 1_048_576  # nodes per shard file (128 chunks; design.md: ~1M nodes per shard)
    graph_chunk: int = 1024  # rows per chunk of per-candidate arrays = the natural read block (Store.chunk_graphs)
    graph_shard: int = 65_536  # rows per shard of per-candidate arrays (64 chunks)
    codec: str = "zstd"  # Blosc inner compressor
    clevel: int = 3  # Blosc compression level (zstd 3: good ratio at streaming speed)
    shuffle: str = "shuffle"  # Blosc byte shuffle; helps float32 coordinates

    def __post_init__(self):
        for name in ("node_chunk", "node_shard", "graph_chunk", "graph_shard"):
            if getattr(self, name) < 1:
                raise ValueError(f"StoreLayout.{name} must be >= 1, got {getattr(self, name)}")
        if self.node_shard % self.node_chunk or self.graph_shard % self.graph_chunk:
            raise ValueError(
                "StoreLayout shard sizes must be multiples of the chunk sizes (zarr sharding), got "
                f"nodes {self.node_shard}/{self.node_chunk}, graphs {self.graph_shard}/{self.graph_chunk}"
            )
        if self.shuffle not in ("noshuffle", "shuffle", "bitshuffle"):
            raise ValueError(f"StoreLayout.shuffle must be noshuffle/shuffle/bitshuffle, got {self.shuffle!r}")

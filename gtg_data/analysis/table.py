"""The mismatch.parquet table: one row per (grasp, frame); schema, part files and their merge."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gtg_data.formats import MISMATCH_TABLE

TABLE_VERSION = MISMATCH_TABLE.version  # gtg_data/formats.py
SCHEMA = pa.schema(
    [
        pa.field("scene", pa.int16()),  # GraspNet scene id
        pa.field("camera", pa.string()),  # "kinect" | "realsense"
        pa.field("frame", pa.int16()),  # annotation id 0..255
        pa.field("object_id", pa.int16()),  # object of the dense label (0-based)
        pa.field("point", pa.int32()),  # dense-label point index p
        pa.field("view", pa.int16()),  # view index v (0..299)
        pa.field("angle", pa.int8()),  # in-plane angle index a (0..11)
        pa.field("depth", pa.int8()),  # depth index d (0..3)
        pa.field("width", pa.float32()),  # label width, metres (as stored; relabel clips it to LabelConfig.max_width)
        pa.field("grasp_depth", pa.float32()),  # label depth, metres
        pa.field("orig_mu", pa.float32()),  # GraspNet friction score mu (lower better, -1 no force closure)
        pa.field("orig_collision", pa.bool_()),  # GraspNet scene collision label
        pa.field("orig_self_collision", pa.bool_()),  # grasp_label 'collision' (gripper vs the object itself;
        #   ignored by graspnetAPI and the baseline, so not part of orig_valid; False when the key is absent)
        pa.field("orig_valid", pa.bool_()),  # 0 < mu and not collided
        pa.field("orig_valid_thresh", pa.bool_()),  # 0 < mu <= fric_thresh and not collided (loadGrasp)
        pa.field("orig_score", pa.float32()),  # 1.1 - mu if valid, 0 if collided, -1 if mu <= 0
        pa.field("cls", pa.int8()),  # recomputed class: 0 collision, 1 low quality, 2 feasible
        pa.field("score", pa.float32()),  # recomputed score: -1, -0.5 or [0, 1]
        pa.field("mu_min", pa.float32()),  # recomputed smallest force-closure mu (inf: none)
        pa.field("collision", pa.bool_()),  # recomputed: some gripper part hits the scene
        pa.field("empty", pa.bool_()),  # recomputed: too few points between the jaws
        pa.field("part", pa.string()),  # name of the first colliding gripper part ("" none)
        pa.field("part_index", pa.int8()),  # its index in the gripper (-1 none)
        pa.field("assigned_object", pa.int32()),  # object the relabeller assigned the grasp to
        pa.field("agreement", pa.string()),  # does the recomputation reproduce the dense label?
        #   analysis.agreement.AGREEMENT_NAMES: agree, beyond_label_grid, float32_contact, pose_rounding, disagree
    ]
)
COLUMNS = tuple(SCHEMA.names)


def to_table(columns: dict[str, np.ndarray]) -> pa.Table:
    """Arrow table in SCHEMA order from a dict of numpy columns (missing or extra keys are an error)."""
    missing = [c for c in COLUMNS if c not in columns]
    extra = sorted(set(columns) - set(COLUMNS))
    if missing or extra:
        raise ValueError(f"mismatch table columns: missing {missing}, unexpected {extra}")
    arrays = [pa.array(np.asarray(columns[f.name]), type=f.type) for f in SCHEMA]
    return pa.Table.from_arrays(arrays, schema=SCHEMA)


def part_path(parts_dir: Path, *, scene: int, camera: str, frames: list[int]) -> Path:
    """File of one task's rows: parts/scene_XXXX_<camera>_<first>-<last>.parquet."""
    return Path(parts_dir) / f"scene_{scene:04d}_{camera}_{frames[0]:04d}-{frames[-1]:04d}.parquet"


class PartWriter:
    """Appends row groups to one task's part file; written to a temporary name, renamed on close."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.tmp = self.path.with_suffix(".parquet.tmp")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = pq.ParquetWriter(self.tmp, SCHEMA)

    def write(self, columns: dict[str, np.ndarray]) -> None:
        table = to_table(columns)
        if table.num_rows:
            self._writer.write_table(table)

    def close(self) -> Path:
        self._writer.close()
        self.tmp.replace(self.path)
        return self.path

    def abort(self) -> None:
        """Drop the unfinished part (a failed task leaves no file behind)."""
        self._writer.close()
        self.tmp.unlink(missing_ok=True)


def merge_parts(parts: list[Path], out_path: Path, metadata: dict | None = None) -> int:
    """Concatenate part files (in the given order) into one Parquet file, row group by row group; rows written."""
    out_path = Path(out_path)
    schema = SCHEMA.with_metadata({"gtg_data.mismatch": json.dumps({"version": TABLE_VERSION, **(metadata or {})})})
    tmp = out_path.with_suffix(".parquet.tmp")
    rows = 0
    with pq.ParquetWriter(tmp, schema) as writer:
        for part in parts:
            f = pq.ParquetFile(part)
            for g in range(f.num_row_groups):
                t = f.read_row_group(g).cast(SCHEMA).replace_schema_metadata(schema.metadata)
                writer.write_table(t)
                rows += t.num_rows
    tmp.replace(out_path)
    return rows


def remove_parts(parts_dir: Path) -> None:
    shutil.rmtree(parts_dir, ignore_errors=True)

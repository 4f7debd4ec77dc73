"""PipelineConfig: the recipe (pipelines/*.toml) as one dataclass composed of the stage configs.

A recipe has one table per stage (`[load]`, `[candidates]`, `[label]`, `[graph]`, `[store]`, `[run]`,
optionally `[synth]`) and a few top-level keys (`name`, `seed`, `root`, `store`). Unknown keys are refused
with a SchemaError naming the key. Two hashes decide what a rerun must redo:

- candidate_config_hash: everything that changes the candidates or the graphs (cloud mask, candidate and
  graph configs, recipe seed). A unit stored with another one is rebuilt.
- label_config_hash: the labelling settings (LabelConfig, its gripper by content). A unit whose
  candidate_config_hash matches but whose label_config_hash differs is only relabelled.

Both are hashes of settings, recorded in each commit record's `config_hashes` ({"candidate", "label"});
the record's own `candidate_hash`/`label_hash` fields are content hashes of the stored arrays.

The gripper is `[label].gripper` (LabelConfig.gripper); a top-level `gripper` key, the older spelling, is
still read into it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gtg_data.cameras import CAMERAS
from gtg_data.candidates import DualCloudConfig
from gtg_data.config import config_hash, from_dict, load_toml, override, to_dict
from gtg_data.errors import SchemaError
from gtg_data.graphs import GraphConfig
from gtg_data.ids import parse_ids
from gtg_data.labels import Gripper, LabelConfig, gripper_for
from gtg_data.pipeline.units import Unit, enumerate_units
from gtg_data.store.format.layout import StoreLayout
from gtg_data.store.format.lock import STALE_AFTER_S

CLOUD_MASKS = ("workspace", "objects", "none")


@dataclass(frozen=True, kw_only=True)
class LoadConfig:
    """Which units to build and which cloud the graphs are cut from."""

    scenes: Any = "0-99"  # paper: the 100 GraspNet-1Billion training scenes; "a-b,c" string or list of ints
    cameras: tuple[str, ...] = CAMERAS  # paper: both cameras
    frames: Any = "0"  # paper: annotation id 0 only
    cloud_mask: str = "workspace"  # scene cloud the graphs are cut from: workspace | objects | none (all valid depth)
    # Voxel grid (mean per cell) of that cloud before graphs are cut: GPG's own 3 mm grid (gpg.md §2), so a
    # graph sees the surface density GPG sampled from and the crop works on ~10x fewer points (design
    # choice; the paper does not say). 0 = the full-resolution cloud.
    cloud_voxel_size: float = 0.003

    def __post_init__(self):
        def normalise(name, value):  # the config is frozen: its values are normalised once, here
            object.__setattr__(self, name, value)

        normalise("scenes", parse_ids(self.scenes, "load.scenes"))
        normalise("frames", parse_ids(self.frames, "load.frames"))
        cameras = self.cameras
        if isinstance(cameras, str):
            cameras = tuple(c for c in cameras.replace(",", " ").split() if c)
        normalise("cameras", tuple(sorted(set(cameras))))
        bad = [c for c in self.cameras if c not in CAMERAS]
        if bad or not self.cameras:
            raise ValueError(f"load.cameras: {bad or 'empty'} not among {list(CAMERAS)}")
        if any(s > 189 for s in self.scenes):
            raise ValueError(f"load.scenes: GraspNet scene ids are 0..189, got {max(self.scenes)}")
        if any(f > 255 for f in self.frames):
            raise ValueError(f"load.frames: GraspNet frame ids are 0..255, got {max(self.frames)}")
        if not float(self.cloud_voxel_size) >= 0:
            raise ValueError(f"load.cloud_voxel_size must be >= 0, got {self.cloud_voxel_size}")
        if self.cloud_mask not in CLOUD_MASKS:
            raise ValueError(f"load.cloud_mask: {self.cloud_mask!r} not among {list(CLOUD_MASKS)}")

    def units(self) -> list[Unit]:
        return enumerate_units(self.scenes, self.cameras, self.frames)


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """How the units are executed (does not change content)."""

    workers: int = 0  # LocalCluster worker processes; 0 = one per CPU core
    retries: int = 1  # extra tries of a failed task (transient errors, a lost worker) before it is recorded
    allowed_failures: int = 1  # worker deaths one task may cause before the scheduler gives up (KilledWorker)
    memory_limit: str = "auto"  # per worker process; "auto" = system memory / workers; e.g. "4GiB"
    heartbeat_s: float = 10.0  # how often the store lock's heartbeat is refreshed while running
    stale_lock_s: float = STALE_AFTER_S  # a lock of another host without heartbeat for this long is taken over
    scheduler: str = ""  # tcp://HOST:8786 of an existing cluster; "" = LocalCluster (or DASK_SCHEDULER_ADDRESS)
    # threads of the compiled kernels (numba's parallel loops) within one unit: 1 = a unit on one core, as the
    # workers are one process per core and the graph stage runs 1 thread; 0 = numba's default (every core,
    # which oversubscribes the machine when every core runs a worker)
    kernel_threads: int = 1

    def __post_init__(self):
        if int(self.workers) < 0 or int(self.retries) < 0 or int(self.allowed_failures) < 0 or int(self.kernel_threads) < 0:
            raise ValueError("run.workers, run.retries, run.allowed_failures and run.kernel_threads must be >= 0")
        if float(self.heartbeat_s) <= 0 or float(self.stale_lock_s) <= float(self.heartbeat_s):
            raise ValueError("run.heartbeat_s must be > 0 and run.stale_lock_s > run.heartbeat_s")


@dataclass(frozen=True, kw_only=True)
class SynthStageConfig:
    """Optional [synth] table: synthesize a GraspNet-layout root before building (the demo)."""

    enabled: bool = False  # synthesize scenes into `out` first (skipped for scenes already there), then read them
    # the folder synthesis writes into and the run then reads as its root: it must be new, empty or written
    # by gtg-data synth (no stage writes into a root of other data); CLI --synth-out sets it
    out: str = ""
    num_scenes: int = 3  # scenes 0..num_scenes-1
    frames: int = 1  # frames per camera
    seed: int = 0  # synthesis seed (independent of the recipe seed)
    noise: bool = True  # simulate sensor noise and holes in the depth images

    def __post_init__(self):
        if int(self.num_scenes) < 1 or int(self.frames) < 1:
            raise ValueError("synth.num_scenes and synth.frames must be >= 1")


@dataclass(frozen=True, kw_only=True)
class PipelineConfig:
    """A whole recipe: paths, seed and one config per stage."""

    name: str = "graspnet-gtg2"  # recipe name, written into the store metadata
    seed: int = 0  # recipe seed; every random choice of a unit is seeded from (seed, scene, camera, frame)
    root: str = ""  # GraspNet root (real or synthesized); CLI --root overrides
    store: str = ""  # output store path or URL (zarr/fsspec); CLI --store overrides
    load: LoadConfig = field(default_factory=LoadConfig)
    candidates: DualCloudConfig = field(default_factory=DualCloudConfig)
    label: LabelConfig = field(default_factory=LabelConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    store_layout: StoreLayout = field(default_factory=StoreLayout)  # the [store] table: chunk/shard sizes, codec
    run: RunConfig = field(default_factory=RunConfig)
    synth: SynthStageConfig = field(default_factory=SynthStageConfig)

    # -- hashes -------------------------------------------------------------------------------------
    def candidate_config_hash(self) -> str:
        """Hash of everything that changes candidates or graphs."""
        return config_hash({
            "seed": int(self.seed),
            "cloud_mask": self.load.cloud_mask,
            "cloud_voxel_size": float(self.load.cloud_voxel_size),
            "candidates": to_dict(self.candidates, content_only=True),
            "graph": to_dict(self.graph, content_only=True),
        })

    def label_config_hash(self, gripper: Gripper | None = None) -> str:
        """Hash of the labelling settings; the gripper by the digest of its TOML's bytes, not by name or path.

        `gripper`: label.gripper already loaded (the runner loads it once and labels with that same object),
        so the hash describes exactly the gripper the labels are computed with. With the "sdf" contact model
        the content hash of every models/XXX/textured.sdf of the root is included, so a changed SDF makes a
        rerun relabel (the contact model itself is a LabelConfig field).
        """
        grip = gripper_for(self.label.gripper, gripper)  # ValueError when a passed gripper is another one
        label = to_dict(self.label, content_only=True)
        label.pop("gripper")  # by content below: renaming or moving a gripper file changes nothing
        doc = {"label": label, "gripper": grip.digest}
        inputs = self.label_inputs()
        if "sdf" in inputs:
            doc["sdf"] = inputs["sdf"]
        return config_hash(doc)

    def label_inputs(self) -> dict[str, Any]:
        """What the labels are computed from besides the settings, as gtg_meta.json `label_inputs` records it:
        the contact model and, with "sdf", {"XXX": content hash of models/XXX/textured.sdf} of the root."""
        out: dict[str, Any] = {"contacts": self.label.contacts}
        if self.label.contacts == "sdf" and self.root:
            from gtg_data.graspnet.sdf import sdf_file_hashes

            out["sdf"] = sdf_file_hashes(self.root)
        return out

    def to_recipe_dict(self) -> dict[str, Any]:
        """The resolved recipe as a TOML-shaped dict (the store path sits in the [store] table as `path`)."""
        d = to_dict(self)
        layout = d.pop("store_layout")
        d["store"] = {"path": d["store"], **layout}
        return d


_TABLES = {"load", "candidates", "label", "graph", "store", "run", "synth"}
_TOP = {"name", "seed", "root", "store", "gripper"}  # gripper: the older spelling of [label].gripper


def config_from_recipe_dict(data: dict[str, Any], source: str = "recipe") -> PipelineConfig:
    """PipelineConfig from a TOML-shaped dict. `store` is the path when a string, the [store] table when a table."""
    data = dict(data)
    unknown = sorted(set(data) - _TABLES - _TOP)
    if unknown:
        raise SchemaError(source, f"unknown key(s) or table(s) {unknown}; known tables {sorted(_TABLES)}, "
                                  f"top-level keys {sorted(_TOP)}")
    kwargs: dict[str, Any] = {k: data[k] for k in ("name", "seed", "root") if k in data}
    store = data.get("store")
    if isinstance(store, dict):
        store = dict(store)
        if "path" in store:
            kwargs["store"] = str(store.pop("path"))
        kwargs["store_layout"] = from_dict(StoreLayout, store, f"{source}[store]")
    elif store is not None:
        kwargs["store"] = str(store)
    label = dict(data.get("label") or {})
    if "gripper" in data:  # the older top-level spelling
        if "gripper" in label and str(label["gripper"]) != str(data["gripper"]):
            raise SchemaError(source, f"gripper given twice: top-level {data['gripper']!r} and "
                                      f"[label].gripper {label['gripper']!r}; keep [label].gripper")
        label["gripper"] = str(data["gripper"])
    kwargs["label"] = from_dict(LabelConfig, label, f"{source}[label]")
    try:
        kwargs["load"] = from_dict(LoadConfig, data.get("load"), f"{source}[load]")
        kwargs["run"] = from_dict(RunConfig, data.get("run"), f"{source}[run]")
        kwargs["synth"] = from_dict(SynthStageConfig, data.get("synth"), f"{source}[synth]")
    except ValueError as exc:
        raise SchemaError(source, str(exc)) from exc
    kwargs["candidates"] = from_dict(DualCloudConfig, data.get("candidates"), f"{source}[candidates]")
    kwargs["graph"] = from_dict(GraphConfig, data.get("graph"), f"{source}[graph]")
    for key in ("seed",):
        if key in kwargs and (not isinstance(kwargs[key], int) or isinstance(kwargs[key], bool)):
            raise SchemaError(source, f"{key} must be an integer, got {kwargs[key]!r}")
    return PipelineConfig(**kwargs)


def load_recipe(path: str | Path) -> PipelineConfig:
    """Read a recipe TOML file into a PipelineConfig (SchemaError naming the file and the bad key)."""
    path = Path(path)
    return config_from_recipe_dict(load_toml(path), str(path))


def with_overrides(cfg: PipelineConfig, *, root=None, store=None, scenes=None, cameras=None, frames=None,
                   workers=None, scheduler=None, gripper=None, synth_out=None,
                   no_synth: bool = False) -> PipelineConfig:
    """A copy of `cfg` with the flags of `gtg-data run` / `demo` applied (None = keep the recipe's value).

    synth_out enables [synth] into that folder (it becomes the root); no_synth disables [synth]."""
    def text(v):
        return None if v is None else str(v)

    return override(cfg, {
        "root": text(root), "store": text(store), "load.scenes": scenes, "load.cameras": cameras,
        "load.frames": frames, "run.workers": None if workers is None else int(workers),
        "run.scheduler": text(scheduler), "label.gripper": text(gripper),
        "synth.enabled": False if no_synth else (True if synth_out is not None else None),
        "synth.out": text(synth_out),
    })

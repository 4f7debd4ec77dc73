"""One unit (scene x camera x frame) of `gtg-data simulate`: labelled grasps -> sample -> trials -> rows.

Grasps and labels come from a store unit (`store` set) or are generated on the frame with the pipeline's
candidate and label stages (root only). Runs in a dask worker; writes its rows to a Parquet part file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from time import perf_counter

import numpy as np

from gtg_data.label_classes import CLASS_COLLISION
from gtg_data.sim.config import SimConfig
from gtg_data.sim.sampling import sample_per_class

LABEL_COLUMNS = ("score", "cls", "mu_min", "object_id", "collision", "empty")
_BODY_CACHE: dict = {}  # per worker: (root, object id, density, decomp) -> BodySpec prototype
_BODY_CACHE_MAX = 64


@dataclass(frozen=True, kw_only=True)
class SimTask:
    root: str
    scene: int
    camera: str
    frame: int
    parts_dir: str
    config: SimConfig = field(default_factory=SimConfig)
    sample: int = 20  # grasps per label class (0 = all)
    score_edges: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    seed: int = 0
    store: str | None = None  # read grasps + labels from this store; None: generate them on the frame
    pipeline: object = None  # PipelineConfig of the candidate/label stages when generating (None: defaults)

    @property
    def key(self) -> str:
        return f"gtg_sim-s{self.scene:04d}_{self.camera}_f{self.frame:04d}"

    @property
    def unit_key(self) -> str:
        from gtg_data.store.format.layout import unit_key

        return unit_key(self.scene, self.camera, self.frame)

    def part_path(self) -> Path:
        return Path(self.parts_dir) / f"{self.unit_key}.parquet"


def _rng(task: SimTask) -> np.random.Generator:
    from gtg_data.pipeline.units import Unit, unit_seed

    return np.random.default_rng(unit_seed(task.seed, Unit(task.scene, task.camera, task.frame)))


def labelled_grasps(task: SimTask, frame):
    """(GraspArray camera frame, dict of label columns) of the unit."""
    from gtg_data.grasp import GraspArray

    if task.store:
        from gtg_data.store import open_store

        cols = open_store(task.store).read_columns(task.unit_key, ["grasp", *LABEL_COLUMNS])
        return GraspArray(np.asarray(cols.pop("grasp"), np.float32)), cols
    from gtg_data.pipeline.config import PipelineConfig
    from gtg_data.pipeline.stages import make_candidates, make_labels
    from gtg_data.pipeline.units import Unit, unit_seed

    cfg = task.pipeline or PipelineConfig()
    cands = make_candidates(frame, cfg, unit_seed(cfg.seed, Unit(task.scene, task.camera, task.frame)))
    res = make_labels(cands.grasps, frame, task.root, cfg)
    return cands.grasps, {k: getattr(res, k) for k in LABEL_COLUMNS}


def force_closure_at(cls, mu_min, mu) -> np.ndarray:
    """The analytic verdict at friction mu: collision-free, not empty, and mu_min <= mu."""
    return (np.asarray(cls) != CLASS_COLLISION) & (np.asarray(mu_min, np.float64) <= float(mu) + 1e-9)


REPORT_EVERY_S = 1.0  # a unit reports its finished trials at most this often (one message for many trials)


def run_unit(task: SimTask, report=None) -> dict:
    """Simulate the sampled grasps of one unit at every friction; write the part file; return counts.

    Progress events go to `report(event)` (gtg_data.fanout.run_units passes it, from dask workers through a
    distributed Queue): {"unit", "planned": trials} once the grasps are sampled, then {"unit", "trials": n}
    for trials finished since the last event."""
    from gtg_data.graspnet import GraspNetRoot
    from gtg_data.sim.frame import frame_bodies, grasps_to_world
    from gtg_data.sim.trial import run_trial
    from gtg_data.sim.world import SimWorld

    t0 = perf_counter()
    root = GraspNetRoot(task.root)
    frame = root.scene(task.scene).camera(task.camera).frame(task.frame)
    grasps, labels = labelled_grasps(task, frame)
    rng = _rng(task)
    idx = sample_per_class(labels["cls"], labels["score"], n=task.sample, edges=task.score_edges, rng=rng)
    cfg = task.config
    cache = _BODY_CACHE.setdefault(task.root, {})
    if len(cache) > _BODY_CACHE_MAX:
        cache.clear()
    world = SimWorld(frame_bodies(frame, root, config=cfg, cache=cache), np.eye(4), hand=cfg.hand, world=cfg.world)
    wg = grasps_to_world(grasps[idx], frame) if len(idx) else grasps[idx]
    R, t = wg.rotations.astype(np.float64), wg.translations.astype(np.float64)
    W, D = wg.widths.astype(np.float64), wg.depths.astype(np.float64)
    rows: dict[str, list] = {k: [] for k in ROW_COLUMNS}
    if report:
        report({"unit": task.unit_key, "planned": int(len(idx) * len(cfg.frictions))})
    unsent, last_sent = 0, perf_counter()
    for mu in cfg.frictions:
        trial_rng = np.random.default_rng([task.seed, task.scene, task.frame, int(round(mu * 1000))])
        fc = force_closure_at(labels["cls"][idx], labels["mu_min"][idx], mu)
        for j, i in enumerate(idx):
            oid = int(labels["object_id"][i])
            r = run_trial(world, R[j], t[j], width=W[j], depth=D[j], target_id=oid, friction=mu, config=cfg.trial,
                          rng=trial_rng)
            for k, v in (("unit", task.unit_key), ("scene", task.scene), ("camera", task.camera),
                         ("frame", task.frame), ("candidate", int(i)), ("label_score", float(labels["score"][i])),
                         ("label_cls", int(labels["cls"][i])), ("mu_min", float(labels["mu_min"][i])),
                         ("collision", bool(labels["collision"][i])), ("empty", bool(labels["empty"][i])),
                         ("force_closure", bool(fc[j]))):
                rows[k].append(v)
            for k, v in r.to_dict().items():
                rows[k].append(v)
            unsent += 1
            if report and perf_counter() - last_sent >= REPORT_EVERY_S:
                report({"unit": task.unit_key, "trials": unsent})
                unsent, last_sent = 0, perf_counter()
    if report and unsent:
        report({"unit": task.unit_key, "trials": unsent})
    write_part(task.part_path(), rows)
    return {"unit": task.unit_key, "grasps": int(len(idx)), "trials": int(len(idx) * len(cfg.frictions)),
            "wall_s": perf_counter() - t0, "trial_wall_s": float(np.sum(rows["wall_time"])) if rows["wall_time"] else 0.0}


ROW_COLUMNS = ("unit", "scene", "camera", "frame", "candidate", "label_score", "label_cls", "mu_min", "collision",
               "empty", "force_closure", "success", "outcome", "friction", "target_id", "rise", "slip", "contacts",
               "grip_width", "hit", "penetration", "approach_force", "sim_time", "wall_time")


def write_part(path: Path, rows: dict[str, list]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {"unit": pa.string(), "camera": pa.string(), "outcome": pa.string(), "hit": pa.string(),
             "scene": pa.int32(), "frame": pa.int32(), "candidate": pa.int64(), "label_cls": pa.int8(),
             "target_id": pa.int32(), "contacts": pa.int32(), "collision": pa.bool_(), "empty": pa.bool_(),
             "force_closure": pa.bool_(), "success": pa.bool_()}
    table = pa.table({k: pa.array(rows[k], types.get(k, pa.float64())) for k in ROW_COLUMNS})
    from gtg_data.files import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)

"""`synthesize`: write GraspNet-layout scenes (images, meta, XML, poses, models) that the reader reads
like the real dataset. Each scene is built in a hidden temporary folder and renamed into place."""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

import numpy as np

from gtg_data.errors import FileError, GtgDataError
from gtg_data.files import write_json
from gtg_data.geometry import invert_transform
from gtg_data.graspnet.constants import CAMERAS, FACTOR_DEPTH, NUM_SCENES, check_camera, intrinsic_matrix
from gtg_data.progress import progress
from gtg_data.synth.cameras import frame_indices, rs_wrt_kn, trajectory
from gtg_data.synth.config import SensorConfig, SynthConfig
from gtg_data.synth.objects import (
    ObjectsConfig,
    load_objects,
    objects_document,
    summary,
    write_objects_json,
)
from gtg_data.synth.placement import CollisionModel, place_objects
from gtg_data.synth.render import SceneRenderer, apply_sensor
from gtg_data.synth.shapes import densify, make_model
from gtg_data.synth.writer import (
    FRAME_FOLDERS,
    depth_to_png,
    label_to_png,
    write_annotation_xml,
    write_meta,
    write_model,
    write_png,
)

log = logging.getLogger(__name__)
_CAMERA_STREAM = {"kinect": 1, "realsense": 2}


class Catalogue:
    """Object models by id: procedural ones built on first use, or user objects (objects_dir), all validated
    up front by gtg_data.synth.objects.load_objects and densified on first use; cached."""

    def __init__(self, config: SynthConfig, seed: int, *, objects_dir: str | Path | None = None,
                 objects_config: ObjectsConfig | None = None):
        self.config = config
        self.seed = seed
        self.objects_dir = objects_dir
        self.objects, self.refused = (load_objects(objects_dir, objects_config) if objects_dir is not None
                                      else (None, []))
        self.size = len(self.objects) if self.objects is not None else config.num_models
        self._cache: dict[int, tuple[str, object, CollisionModel]] = {}

    def get(self, obj_id: int):
        """(name, trimesh, CollisionModel) of object `obj_id`."""
        if obj_id not in self._cache:
            if self.objects is not None:
                o = self.objects[obj_id]
                mesh = densify(o.mesh, self.config.vertex_spacing)
                name = f"{o.name}_{obj_id:03d}"
            else:
                family, mesh = make_model(obj_id, self.seed, self.config)
                name = f"synth_{family}_{obj_id:03d}"
            self._cache[obj_id] = (name, mesh, CollisionModel(mesh))
        return self._cache[obj_id]


def _check_args(num_scenes, frames, cameras, first_scene, config):
    if int(num_scenes) < 1:
        raise ValueError(f"num_scenes must be >= 1, got {num_scenes}")
    if not 0 <= int(first_scene) or int(first_scene) + int(num_scenes) > NUM_SCENES:
        raise ValueError(f"scenes {first_scene}..{first_scene + num_scenes - 1} exceed GraspNet's ids 0..{NUM_SCENES - 1}")
    cams = tuple(cameras)
    if not cams:
        raise ValueError("at least one camera is needed")
    for c in cams:
        check_camera(c)
    if len(set(cams)) != len(cams):
        raise ValueError(f"duplicate cameras in {cams}")
    frame_indices(frames, config)
    return cams


def synthesize(out_root, *, num_scenes: int = 2, frames: int = 4, seed: int = 0, cameras=CAMERAS, objects_dir=None,
               noise: bool = True, dense_labels: bool = False, config: SynthConfig | None = None,
               first_scene: int = 0, objects_config: ObjectsConfig | None = None) -> list[int]:
    """Write scenes first_scene .. first_scene+num_scenes-1 under out_root (GraspNet layout, §a.1) and return
    their ids. Deterministic for a seed. A scene folder that already exists is an error (nothing is
    overwritten), and so is a damaged gtg_synth.json marker (FileError). With objects_dir, every mesh is validated (objects_config: units, scale, repair) before
    anything is written and models/objects.json records them. Each scene appears complete and is recorded
    in the gtg_synth.json marker as soon as it is written, so an interrupted run leaves a consistent root.
    dense_labels=True then runs gtg_data.labels.dense.write_dense_labels(root, scene_ids)."""
    config = config or SynthConfig()
    cams = _check_args(num_scenes, frames, cameras, first_scene, config)
    out_root = Path(out_root)
    scenes_dir = out_root / "scenes"
    ids = list(range(int(first_scene), int(first_scene) + int(num_scenes)))
    clash = [scenes_dir / f"scene_{s:04d}" for s in ids if (scenes_dir / f"scene_{s:04d}").exists()]
    if clash:
        raise ValueError(f"{clash[0]} already exists; choose other scenes (--first-scene) or remove it")
    _read_marker(out_root)  # a damaged marker is refused before anything is written
    catalogue = Catalogue(config, seed, objects_dir=objects_dir, objects_config=objects_config)  # validates user objects: nothing written yet
    if catalogue.objects is not None:
        from gtg_data.synth.objects import check_objects_json

        check_objects_json(out_root / "models", objects_document(catalogue.objects, objects_dir, catalogue.refused))
        log.debug("objects: %s", summary(catalogue.objects, catalogue.refused))
    scenes_dir.mkdir(parents=True, exist_ok=True)
    if catalogue.objects is not None:
        write_objects_json(out_root / "models", catalogue.objects, folder=objects_dir, refused=catalogue.refused)
    for sid in progress(ids, total=len(ids), desc="synth scenes", unit="scene"):
        write_scene(out_root, sid, catalogue, frames=frames, cameras=cams, noise=noise, seed=seed, config=config)
        _write_marker(out_root, [sid], seed)
    if dense_labels:
        try:
            from gtg_data.labels.dense import write_dense_labels
        except ImportError as exc:
            raise GtgDataError(f"dense labels need gtg_data.labels.dense, which is not available: {exc}") from exc
        write_dense_labels(out_root, ids)
    _write_marker(out_root, ids, seed)
    return ids


SYNTH_MARKER = "gtg_synth.json"  # at the root of a synthesized dataset: tells tools the data is synthetic


def _read_marker(out_root: Path) -> dict | None:
    """The gtg_synth.json marker of out_root (None when absent). A marker that is not a JSON object with a
    `scenes` table is refused (FileError naming it): replacing it would lose the record of the scenes that
    earlier runs wrote, and the tools that read the marker would no longer know the root is synthetic."""
    import json

    path = Path(out_root) / SYNTH_MARKER
    if not path.is_file():
        return None
    try:
        info = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise FileError(path, f"the synth marker is not valid JSON ({exc}); restore it, or remove it to start "
                              "a new record (the scenes it listed are then no longer recorded)") from exc
    if not isinstance(info, dict) or not isinstance(info.get("scenes", {}), dict):
        raise FileError(path, "the synth marker is not a JSON object with a \"scenes\" table; restore it, or "
                              "remove it to start a new record")
    return info


def _write_marker(out_root: Path, ids: list[int], seed: int) -> None:
    """Record at the root which scenes gtg-data synthesized (and with which seed and version)."""
    import gtg_data

    path = Path(out_root) / SYNTH_MARKER
    info = _read_marker(out_root) or {"generator": "gtg-data synth", "version": gtg_data.__version__, "scenes": {}}
    info.setdefault("scenes", {}).update({str(s): {"seed": int(seed)} for s in ids})
    write_json(path, info, indent=1, sort_keys=True)


def is_synthetic_root(root) -> bool:
    """True when `root` was written by gtg-data synth (it carries the gtg_synth.json marker)."""
    return (Path(root) / SYNTH_MARKER).is_file()


def write_scene(out_root: Path, scene_id: int, catalogue: Catalogue, *, frames: int, cameras, noise: bool, seed: int,
                config: SynthConfig) -> Path:
    """Place objects, render every frame of every camera and write scene_XXXX atomically (temp + rename)."""
    rng = np.random.default_rng([seed, scene_id])
    n = min(int(rng.integers(config.min_objects, config.max_objects + 1)), catalogue.size)
    chosen = [int(i) for i in rng.choice(catalogue.size, n, replace=False)]
    models = {oid: catalogue.get(oid)[2] for oid in chosen}
    placed = place_objects(models, chosen, rng=rng, config=config)
    obj_ids = [p.obj_id for p in placed]
    poses_table = {p.obj_id: p.pose for p in placed}
    names = [catalogue.get(o)[0] for o in obj_ids]
    for oid in obj_ids:
        write_model(out_root / "models", oid, catalogue.get(oid)[1], sdf_dim=config.sdf_dim or None,
                    sdf_padding=config.sdf_padding)
    path_kn = trajectory(config, rng)[frame_indices(frames, config)]
    rig = rs_wrt_kn(config)
    renderer = SceneRenderer({o: catalogue.get(o)[1] for o in obj_ids}, poses_table, config)

    final = out_root / "scenes" / f"scene_{scene_id:04d}"
    tmp = out_root / "scenes" / f".scene_{scene_id:04d}.partial-{os.getpid()}"
    for stale in tmp.parent.glob(f".scene_{scene_id:04d}.partial-*"):  # left by a killed run of this scene
        shutil.rmtree(stale, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        (tmp / "object_id_list.txt").write_text("".join(f"{o}\n" for o in obj_ids))
        np.save(tmp / "rs_wrt_kn.npy", rig)
        for cam in cameras:
            T_table_cam = path_kn if cam == "kinect" else path_kn @ rig
            _write_camera(tmp / cam, cam, T_table_cam, renderer, obj_ids, names, poses_table,
                          _sensor(config, cam, noise), seed, scene_id)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def _sensor(config: SynthConfig, camera: str, noise: bool) -> SensorConfig:
    s = config.sensor(camera)
    return s if noise else SensorConfig(noise=False)


def _write_camera(folder: Path, cam: str, T_table_cam: np.ndarray, renderer: SceneRenderer, obj_ids, names,
                  poses_table, sensor: SensorConfig, seed: int, scene_id: int) -> None:
    for sub in FRAME_FOLDERS:
        (folder / sub).mkdir(parents=True)
    K = intrinsic_matrix(cam)
    cam0 = T_table_cam[0]
    camera_poses = np.stack([invert_transform(cam0) @ T for T in T_table_cam])
    camera_poses[0] = np.eye(4)
    np.save(folder / "camK.npy", K)
    np.save(folder / "cam0_wrt_table.npy", cam0)
    np.save(folder / "camera_poses.npy", camera_poses)
    for i, T in enumerate(T_table_cam):
        res = renderer.render(T, K)
        rng = np.random.default_rng([seed, scene_id, _CAMERA_STREAM[cam], i])
        depth, rgb = apply_sensor(res, sensor, rng)
        T_cam_table = invert_transform(T)
        poses_cam = [T_cam_table @ poses_table[o] for o in obj_ids]
        name = f"{i:04d}"
        write_png(folder / "rgb" / f"{name}.png", rgb)
        write_png(folder / "depth" / f"{name}.png", depth_to_png(depth, FACTOR_DEPTH))
        write_png(folder / "label" / f"{name}.png", label_to_png(res.label))
        write_meta(folder / "meta" / f"{name}.mat", K, FACTOR_DEPTH, obj_ids, poses_cam)
        write_annotation_xml(folder / "annotations" / f"{name}.xml", obj_ids, names, poses_cam)

"""Simulated tabletop scenes of the cell: a catalogue of nine objects (paper: nine household objects),
random subsets of 5-8 placed on the table in stable, non-penetrating poses. Reuses gtg_data.synth's
procedural catalogue (make_model) and placement (CollisionModel, place_objects)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from gtg_data.geometry import make_transform


@dataclass(frozen=True, kw_only=True)
class CellSceneConfig:
    """Layout of the simulated cell (metres, robot base frame: Delta base centre, z up)."""

    catalogue_models: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6, 8, 10)  # paper: nine household objects; synth
    #   catalogue ids (families box, cylinder, capsule, sphere, ellipsoid, cone, bottle, cup, l_bracket)
    catalogue_seed: int = 0  # fixes the catalogue's shapes and sizes (like a fixed physical object set)
    min_objects: int = 5  # paper: a random subset of 5-8 objects per scene
    max_objects: int = 8
    min_size: float = 0.03  # smallest object dimension [design choice: graspable by a 10 cm gripper]
    max_size: float = 0.08  # largest sampled dimension of box-like families [design choice]
    max_size_tall: float = 0.14  # largest dimension for bottle/cup/cone (synth needs >= 0.135 for bottles)
    placement_radius: float = 0.12  # object centres within this disc around the workspace centre
    table_z: float = -0.58  # table top height in the base frame (the Delta reaches it, see docs/robot.md)
    table_size: tuple[float, float] = (1.0, 1.0)  # table slab x, y extent
    table_thickness: float = 0.05  # slab below the top
    camera_eye: tuple[float, float, float] = (0.0, -0.32, 0.0)  # Kinect position in the base frame
    camera_target: tuple[float, float, float] = (0.0, 0.0, -0.58)  # point the Kinect looks at
    camera_to_base: tuple[float, ...] | None = None  # 16 values (row-major 4x4) from a calibration file;
    #   overrides camera_eye/camera_target when given

    def __post_init__(self):
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError(f"CellSceneConfig: need 1 <= min_objects <= max_objects, got {self.min_objects}-{self.max_objects}")
        if len(self.catalogue_models) < self.max_objects:
            raise ValueError(f"CellSceneConfig: {len(self.catalogue_models)} catalogue models < max_objects {self.max_objects}")

    def camera_pose(self) -> np.ndarray:
        """T_base<-camera optical frame: the calibration when given, else look-at from eye to target."""
        if self.camera_to_base is not None:
            return np.asarray(self.camera_to_base, np.float64).reshape(4, 4)
        from gtg_data.capture.simulated import look_at

        return look_at(self.camera_eye, self.camera_target)

    @property
    def table_to_base(self) -> np.ndarray:
        """T_base<-table: the table frame has its origin on the table top, z up."""
        return make_transform(np.eye(3), [0.0, 0.0, self.table_z])


@dataclass
class SimObject:
    object_id: int
    name: str
    mesh: trimesh.Trimesh  # object frame
    pose: np.ndarray  # (4,4) T_base<-obj
    color: np.ndarray  # (3,) uint8

    def mesh_in_base(self) -> trimesh.Trimesh:
        m = self.mesh.copy()
        m.apply_transform(self.pose)
        return m


@dataclass
class CellScene:
    """The true state of the simulated table: which objects lie where."""

    config: CellSceneConfig
    objects: list[SimObject] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.objects)

    @property
    def object_ids(self) -> list[int]:
        return [o.object_id for o in self.objects]

    def table_mesh(self) -> trimesh.Trimesh:
        c = self.config
        m = trimesh.creation.box([c.table_size[0], c.table_size[1], c.table_thickness])
        m.apply_translation([0.0, 0.0, c.table_z - c.table_thickness / 2])
        return m

    def render_inputs(self):
        """(meshes, colours, labels) for SimulatedKinect.set_scene: the table (label -1) then the objects."""
        meshes = [self.table_mesh()] + [o.mesh_in_base() for o in self.objects]
        colors = np.vstack([[[150, 140, 130]]] + [o.color[None] for o in self.objects]).astype(np.uint8)
        labels = np.array([-1] + self.object_ids, np.int64)
        return meshes, colors, labels

    def remove(self, object_id: int) -> None:
        before = len(self.objects)
        self.objects = [o for o in self.objects if o.object_id != object_id]
        if len(self.objects) == before:
            raise ValueError(f"object {object_id} is not in the scene (objects: {self.object_ids})")

    def scene_model(self):
        """gtg_data.labels SceneModel of the true meshes, in the base frame (the relabeller's 'camera' frame)."""
        from gtg_data.labels import SceneModel

        return SceneModel(self.object_ids, [o.pose for o in self.objects],
                          [np.asarray(o.mesh.vertices) for o in self.objects], meshes=[o.mesh for o in self.objects],
                          table_to_camera=self.config.table_to_base)

    def summary(self) -> list[dict]:
        return [{"object_id": o.object_id, "name": o.name, "pose": o.pose.tolist()} for o in self.objects]


TALL_FAMILIES = ("bottle", "cup", "cone")


def _synth_config(config: CellSceneConfig, tall: bool = False):
    from gtg_data.synth.config import SynthConfig

    return SynthConfig(min_size=config.min_size, max_size=config.max_size_tall if tall else config.max_size,
                       placement_radius=config.placement_radius, num_models=max(config.catalogue_models) + 1,
                       min_objects=1, max_objects=len(config.catalogue_models))


class Catalogue:
    """The cell's object set: meshes and stable poses, built once (gtg_data.synth.shapes.make_model)."""

    def __init__(self, config: CellSceneConfig = CellSceneConfig()):
        from gtg_data.synth.placement import CollisionModel
        from gtg_data.synth.render import object_color
        from gtg_data.synth.shapes import FAMILIES, make_model

        self.config = config
        families = list(FAMILIES)
        self.names, self.models, self.colors = {}, {}, {}
        for oid in config.catalogue_models:
            tall = families[oid % len(families)] in TALL_FAMILIES
            name, mesh = make_model(oid, config.catalogue_seed, _synth_config(config, tall))
            self.names[oid] = name
            self.models[oid] = CollisionModel(mesh)
            self.colors[oid] = np.round(object_color(oid) * 255).astype(np.uint8)

    def make_scene(self, rng: np.random.Generator, num_objects: int | None = None) -> CellScene:
        """A random subset of the catalogue placed on the table (synth.placement.place_objects)."""
        from gtg_data.synth.placement import place_objects

        c = self.config
        n = int(rng.integers(c.min_objects, c.max_objects + 1)) if num_objects is None else int(num_objects)
        if not 1 <= n <= len(c.catalogue_models):
            raise ValueError(f"num_objects must be in 1..{len(c.catalogue_models)}, got {n}")
        ids = sorted(rng.choice(np.asarray(c.catalogue_models), size=n, replace=False).tolist())
        placed = place_objects(self.models, ids, rng=rng, config=_synth_config(c))
        T_bt = c.table_to_base
        objs = [SimObject(p.obj_id, self.names[p.obj_id], self.models[p.obj_id].mesh, T_bt @ p.pose,
                          self.colors[p.obj_id]) for p in placed]
        return CellScene(c, objs)


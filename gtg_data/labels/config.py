"""LabelConfig: every number of the relabelling (paper sub:m4; graspnet.md §c.1-§c.5), one dataclass."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gtg_data.config import non_content
from gtg_data.labels.sdf_contacts import SdfContactConfig


def _default_grid() -> tuple[float, ...]:
    return tuple(round(0.1 * i, 1) for i in range(1, 13))


@dataclass(frozen=True, kw_only=True)
class LabelConfig:
    """Every number of the relabelling and the gripper model; written into output metadata via to_dict()."""

    mu_grid: tuple[float, ...] = field(default_factory=_default_grid)  # 0.1..1.2 step 0.1 (GraspNet's 0.1 grid, up to the evaluator's 1.2)
    mu_max: float = 1.2  # largest friction still "feasible" (the evaluator's largest mu); score 0 there
    quantize: bool = True  # score from the grid value mu_q (True) or from the exact mu_min (False)
    max_width: float | None = 0.1  # widths clipped to [0, max_width] as the evaluator does (§c.1 step 1); None keeps them
    voxel_size: float = 0.008  # model-point voxel size (evaluator §c.1); used by SceneModel.from_frame callers
    assign: str = "nearest"  # "nearest": evaluator's nearest model point (§c.1 step 3); "column": the grasp's object id
    empty_points: str = "all"  # "all": empty counts all objects + table (§c.8.5); "object": assigned object only
    contact_at_fingertip: bool = True  # contact line at t + depth * approach (§c.4, §c.8.7); False: at t
    collision_mode: str = "points"  # "points": evaluator point test; "exact": python-fcl boxes vs meshes + table box
    chunk: int = non_content(128, why="memory: grasps per vectorised block")  # grasps per vectorised block (memory ~ chunk x local points x 12 bytes)
    gripper: str = "evaluator"  # gripper model: evaluator | baseline | full_body | path to a TOML (resolve_gripper)
    # "sdf": contacts and normals on the object's textured.sdf exactly as the evaluator finds them (§c.5);
    # "mesh": rays cast on the mesh with its face normals (better geometry, not the evaluator's answer)
    contacts: str = "sdf"
    sdf: SdfContactConfig = field(default_factory=SdfContactConfig)  # the evaluator's SDF contact quirks

    def __post_init__(self):
        object.__setattr__(self, "mu_grid", tuple(float(x) for x in self.mu_grid))  # lists from TOML/JSON
        if isinstance(self.sdf, dict):
            object.__setattr__(self, "sdf", SdfContactConfig(**self.sdf))
        for name, allowed in (("assign", ("nearest", "column")), ("empty_points", ("all", "object")),
                              ("collision_mode", ("points", "exact")), ("contacts", ("sdf", "mesh"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"LabelConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.max_width is not None and not self.max_width > 0:
            raise ValueError(f"LabelConfig.max_width must be > 0 or None, got {self.max_width}")
        if not isinstance(self.gripper, str) or not self.gripper:
            raise ValueError(f"LabelConfig.gripper must be a built-in name or a TOML path, got {self.gripper!r}")
        if int(self.chunk) < 1:
            raise ValueError(f"LabelConfig.chunk must be >= 1, got {self.chunk}")
        g = np.asarray(self.mu_grid, np.float64)
        if g.ndim != 1 or len(g) < 2 or np.any(np.diff(g) <= 0) or g[0] <= 0:
            raise ValueError(f"LabelConfig.mu_grid must be >= 2 increasing positive values, got {self.mu_grid}")
        if not np.isclose(g[-1], self.mu_max):
            raise ValueError(f"LabelConfig.mu_max ({self.mu_max}) must equal the last mu_grid value ({g[-1]})")

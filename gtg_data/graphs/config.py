"""GraphConfig: every number of the candidate-graph construction (paper subsec:m2, gpg.md §10-§11)."""

from __future__ import annotations

from dataclasses import dataclass

from gtg_data.config import non_content


@dataclass(frozen=True, kw_only=True)
class GraphConfig:
    """Region bounds, sampling counts and batching of the gripper-frame candidate graphs.

    Inside box (gpg.md §10, GPG's closing region in the GraspNet t-frame):
        x in (depth - hand_depth, depth), |y| < width/2, |z| < height/2  (all strict).
    Outside box (gpg.md §11, design choice: margins are not published):
        x in (depth - hand_depth - margin_back, depth + margin_front),
        |y| < width/2 + finger_width + margin_side, |z| < height/2 + margin_z,  minus the inside box.
    """

    hand_depth: float = 0.06  # m, finger length base->tip (GPG hand_depth, gpg.md §1); inside box x extent
    finger_width: float = 0.01  # m, finger thickness along the closing axis (GPG finger_width, gpg.md §1)
    margin_back: float = 0.02  # m, outside box reaches this far behind the finger bases (design choice)
    margin_front: float = 0.02  # m, outside box reaches this far beyond the fingertips (design choice)
    margin_side: float = 0.02  # m, outside box beyond the outer finger faces along y (design choice)
    margin_z: float = 0.02  # m, outside box above/below the hand slab along z (design choice)
    max_inside: int = 70  # FPS keeps at most this many inside points (paper subsec:m2: 70)
    max_outside: int = 70  # FPS keeps at most this many outside points (paper subsec:m2: 70)
    k: int = 5  # neighbours per node of the kNN graph (paper subsec:m2: k = 5)
    batch_size: int = non_content(256, why="memory/speed: candidates per FPS batch")  # most candidates processed together in one padded FPS batch (memory/speed)
    max_batch_points: int = non_content(65_536, why="memory/speed: padded points per FPS batch")  # cap on padded points (batch x region size) per FPS batch: keeps its buffers in L2
    crop_cell: float = non_content(0.015, why="speed: cell of the crop prefilter grid")  # m, grid cell edge of the crop prefilter (speed only: results do not depend on it)
    crop_slots: int = non_content(12, why="speed: points per stored row of a crop grid cell")  # points per stored row of a grid cell (dense crop blocks; speed only)
    knn_batch: int = non_content(32, why="memory/speed: graphs per kNN distance batch")  # graphs per batched kNN distance matrix (32 x 140 x 140 float32 = 2.5 MB)
    threads: int = non_content(1, why="speed: chunks built in parallel threads")  # chunks built in parallel threads (1 in pipeline workers, one process per core; the
    # on-line cell scorer may use the machine's cores)
    crop_chunk: int = non_content(1024, why="memory: candidates per crop pass")  # candidates per crop pass (bounds the memory of the crop blocks)

    def __post_init__(self):
        for name in ("hand_depth", "finger_width"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GraphConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.crop_cell > 0:
            raise ValueError(f"GraphConfig.crop_cell must be > 0, got {self.crop_cell}")
        for name in ("margin_back", "margin_front", "margin_side", "margin_z"):
            if getattr(self, name) < 0:
                raise ValueError(f"GraphConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.max_inside < 0 or self.max_outside < 0 or self.max_inside + self.max_outside < 1:
            raise ValueError(
                f"GraphConfig.max_inside/max_outside must be >= 0 with a positive sum, got "
                f"{self.max_inside}/{self.max_outside}"
            )
        if self.max_nodes > 256:
            raise ValueError(
                f"GraphConfig.max_inside + max_outside = {self.max_nodes} > 256: neighbour indices are uint8"
            )
        if not 1 <= self.k < 256:
            raise ValueError(f"GraphConfig.k must be in 1..255, got {self.k}")
        if min(self.batch_size, self.max_batch_points, self.crop_chunk, self.knn_batch, self.crop_slots, self.threads) < 1:
            raise ValueError(
                "GraphConfig.batch_size, max_batch_points, crop_chunk, crop_slots, knn_batch and threads must be >= 1")

    @property
    def max_nodes(self) -> int:
        """Most nodes one graph can have (140 with the paper's values)."""
        return self.max_inside + self.max_outside

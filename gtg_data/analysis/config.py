"""Configuration of the GraspNet label-mismatch analysis (paper sub:m4, fig:graspnet_mismatch)."""

from __future__ import annotations

from dataclasses import dataclass, field

SAMPLING_MODES = ("stratified", "uniform", "valid")
X_AXES = ("score", "mu")


def _label_grid() -> tuple[float, ...]:
    return tuple(round(0.1 * i, 1) for i in range(1, 11))


@dataclass(frozen=True, kw_only=True)
class MismatchConfig:
    """What to sample from GraspNet's dense labels and how to bin the results.

    Sampling is per scene (the same sample for every camera and frame of a scene, so frames are
    comparable), seeded by (seed, scene id).
    """

    sample: int = 20000  # grasps drawn per scene (over all its objects); 0 = every entry (small scenes only)
    sampling: str = "stratified"  # "stratified": valid_fraction of the sample from originally valid entries,
    #   the rest from invalid ones; "uniform": uniformly over all entries; "valid": only originally valid ones
    valid_fraction: float = 0.5  # share of originally valid grasps in a "stratified" sample
    seed: int = 0  # base seed; scene s uses numpy.random.default_rng([seed, s])
    fric_thresh: float = 0.4  # graspnetAPI loadGrasp's fric_coef_thresh (graspnet.md §b.4, §d.2)
    chunk: int = 4096  # grasps relabelled per call (bounds the relabeller's memory)
    frames_per_unit: int = 1  # frames of one (scene, camera) handled by one task; >1 amortises label reads
    x_axis: str = "score"  # mismatch figure x axis: "score" (GraspNet score 1.1 - mu) or "mu" (raw friction)
    hist_bins_x: int = 44  # bins of the mismatch figure over x in [-1.1, 1.1]
    hist_bins_y: int = 44  # bins of the mismatch figure over the recomputed score in [-1.1, 1.1]
    label_bins: int = 44  # bins of the per-camera label histogram over [-1.1, 1.1]
    # the friction grid of the dense labels (GraspNet's 0.1..1.0, graspnet.md §d.1): a recomputed mu_min is
    # written on it to compare with a label; beyond its end the label can only say -1 (analysis.agreement)
    label_mu_grid: tuple[float, ...] = field(default_factory=_label_grid)
    # metres a scene point may sit from where the labels saw it: GraspNet's 4-decimal poses (§a.4) move an
    # object by <= 8.7e-5 m plus 2e-4 rad x lever arm (~0.1 m), for the grasp's object and the point's, in the
    # labels' frame and in the frame checked: 4 x 1.1e-4 m. Collision verdicts undecided within it (or by the
    # evaluator's per-view workspace box) are "frame_dependent" rows (analysis.agreement); 0 switches that off
    pose_tolerance: float = 5e-4

    def __post_init__(self):
        object.__setattr__(self, "label_mu_grid", tuple(float(x) for x in self.label_mu_grid))  # lists from JSON
        g = self.label_mu_grid
        if len(g) < 1 or g[0] <= 0 or any(b <= a for a, b in zip(g, g[1:])):
            raise ValueError(f"MismatchConfig.label_mu_grid must be increasing positive values, got {g}")
        if not self.pose_tolerance >= 0:
            raise ValueError(f"MismatchConfig.pose_tolerance must be >= 0 metres, got {self.pose_tolerance}")
        if self.sample < 0:
            raise ValueError(f"MismatchConfig.sample must be >= 0, got {self.sample}")
        if self.sampling not in SAMPLING_MODES:
            raise ValueError(f"MismatchConfig.sampling must be one of {SAMPLING_MODES}, got {self.sampling!r}")
        if not 0.0 <= self.valid_fraction <= 1.0:
            raise ValueError(f"MismatchConfig.valid_fraction must be in [0, 1], got {self.valid_fraction}")
        if not self.fric_thresh > 0:
            raise ValueError(f"MismatchConfig.fric_thresh must be > 0, got {self.fric_thresh}")
        if self.chunk < 1:
            raise ValueError(f"MismatchConfig.chunk must be >= 1, got {self.chunk}")
        if self.frames_per_unit < 1:
            raise ValueError(f"MismatchConfig.frames_per_unit must be >= 1, got {self.frames_per_unit}")
        if self.x_axis not in X_AXES:
            raise ValueError(f"MismatchConfig.x_axis must be one of {X_AXES}, got {self.x_axis!r}")
        for name in ("hist_bins_x", "hist_bins_y", "label_bins"):
            if getattr(self, name) < 2:
                raise ValueError(f"MismatchConfig.{name} must be >= 2, got {getattr(self, name)}")

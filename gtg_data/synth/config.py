"""Configuration of the scene synthesizer: catalogue, clutter, camera trajectory, sensor model."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """Depth-sensor realism of one camera. All effects are off when `noise` is False (exact depth)."""

    noise: bool = True  # master switch for this camera (the synthesize(noise=False) flag turns all cameras off)
    depth_sigma_coeff: float = 0.0025  # a in sigma = a * z^2 (1/m); 1 mm at 0.63 m, of the order of ToF/stereo sensors
    edge_jump: float = 0.01  # m; a pixel whose 4-neighbour depth differs by more is a depth discontinuity
    edge_dilation_px: int = 1  # discontinuity pixels are grown by this many pixels and dropped
    grazing_angle_deg: float = 75.0  # depth is dropped where the ray meets the surface more obliquely than this
    hole_rate: float = 15.0  # mean number (Poisson) of random round holes per image
    hole_radius_px: tuple[int, int] = (2, 10)  # radius range of a random hole, pixels
    rgb_noise_std: float = 2.0  # std of additive colour noise, uint8 levels


@dataclass(frozen=True, kw_only=True)
class SynthConfig:
    """What `synthesize` builds. Distances in metres, angles in degrees where the name says _deg."""

    num_models: int = 88  # catalogue size, ids 000..087 like GraspNet-1Billion (ignored with objects_dir)
    min_objects: int = 5  # objects per scene, lower bound (inclusive)
    max_objects: int = 10  # objects per scene, upper bound (inclusive)
    min_size: float = 0.02  # smallest sampled object dimension (2 cm)
    max_size: float = 0.15  # largest sampled object dimension (15 cm)
    vertex_spacing: float = 0.0025  # target surface vertex spacing of written meshes (a scanned-model density)
    placement_radius: float = 0.14  # objects' centres lie in this disc around the table origin
    touch_fraction: float = 0.5  # share of objects slid towards the others until (almost) touching
    slide_step: float = 0.002  # step of that slide; the final gap is below it
    max_placement_tries: int = 60  # random placements tried per object before it is left out
    table_size: tuple[float, float] = (1.0, 1.0)  # rendered table slab x, y extent (the evaluator's slab, §a.5)
    table_thickness: float = 0.05  # slab z in [-thickness, 0]; top at z = 0 (§a.5)
    trajectory_length: int = 256  # poses on the camera path; F written frames are spread evenly along it
    distance_range: tuple[float, float] = (0.4, 0.7)  # camera distance from the look-at point
    elevation_deg_range: tuple[float, float] = (30.0, 80.0)  # camera elevation above the table plane
    elevation_cycles: float = 4.0  # elevation oscillations along the path
    distance_cycles: float = 3.0  # distance oscillations along the path
    look_at_height: float = 0.03  # look-at point above the table origin
    rs_wrt_kn_offset: tuple[float, float, float] = (0.06, 0.0, 0.0)  # RealSense origin in the Kinect frame
    # textured.sdf of every model, as GraspNet's (SDFGen via dex-net's mesh processor: 100^3 cells, 5 cells of
    # padding); the evaluator's force-closure contacts are found on it. sdf_dim = 0 writes none.
    sdf_dim: int = 100
    sdf_padding: int = 5
    # Per-camera sensor models. Both start from the SensorConfig defaults, so a partial [synth.realsense] TOML
    # table (which config.from_dict fills from those class defaults) means the same as in Python.
    kinect: SensorConfig = field(default_factory=SensorConfig)
    realsense: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self):
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError(f"need 1 <= min_objects <= max_objects, got {self.min_objects}, {self.max_objects}")
        if not 0 < self.min_size < self.max_size:
            raise ValueError(f"need 0 < min_size < max_size, got {self.min_size}, {self.max_size}")
        if self.vertex_spacing <= 0 or self.vertex_spacing > 0.02:
            raise ValueError(f"vertex_spacing must be in (0, 0.02] m, got {self.vertex_spacing}")
        if self.num_models < 1:
            raise ValueError(f"num_models must be >= 1, got {self.num_models}")
        if self.sdf_dim and not 2 * max(int(self.sdf_padding), 1) < int(self.sdf_dim):
            raise ValueError(f"sdf_dim ({self.sdf_dim}) must exceed 2 * sdf_padding ({self.sdf_padding}), or be 0")
        if self.trajectory_length < 1:
            raise ValueError(f"trajectory_length must be >= 1, got {self.trajectory_length}")

    def sensor(self, camera: str) -> SensorConfig:
        return {"kinect": self.kinect, "realsense": self.realsense}[camera]

"""The demo job (`gtg-data demo`, `make demo`): synthesize scenes -> build a store with the demo recipe.

The recipe is pipelines/demo.toml of the source checkout (Path(gtg_data.__file__).parents[1] /
"pipelines"); an installed wheel has no pipelines/ folder, so an embedded copy of that recipe
(DEMO_RECIPE_TOML, kept equal to the file by a test) is used instead.
"""

from __future__ import annotations

import logging
from pathlib import Path

import gtg_data
from gtg_data.config import override, tomllib
from gtg_data.pipeline.config import PipelineConfig, config_from_recipe_dict, load_recipe, with_overrides

log = logging.getLogger(__name__)

# Embedded copy of pipelines/demo.toml (the fallback when the file is not there).
DEMO_RECIPE_TOML = """
name = "demo"
seed = 0

[synth]
enabled = true
num_scenes = 3
frames = 1
seed = 0
noise = true

[load]
scenes = "0-2"
cameras = ["kinect", "realsense"]
frames = "0"

[candidates.gpg]
num_samples = 60

[label]
gripper = "evaluator"

[run]
retries = 1
"""


def pipelines_dir() -> Path:
    """The recipes folder of the source checkout (may not exist in an installed wheel)."""
    return Path(gtg_data.__file__).resolve().parents[1] / "pipelines"


def demo_recipe() -> tuple[PipelineConfig, str]:
    """The demo recipe and where it came from (the file, or "embedded" when the file is missing)."""
    path = pipelines_dir() / "demo.toml"
    if path.is_file():
        return load_recipe(path), str(path)
    return config_from_recipe_dict(tomllib.loads(DEMO_RECIPE_TOML), "embedded demo recipe"), "embedded"


def demo_config(out: str | Path, *, num_scenes: int | None = None, cameras=None, workers: int | None = None,
                scheduler: str | None = None) -> PipelineConfig:
    """The demo recipe synthesizing into out/graspnet (its own folder, then read as the root) and writing
    out/store.zarr, with optional overrides."""
    cfg, source = demo_recipe()
    log.info("demo recipe: %s", source)
    out = Path(out)
    scenes = None
    if num_scenes is not None:
        if int(num_scenes) < 1:
            raise ValueError(f"--scenes must be >= 1, got {num_scenes}")
        cfg = override(cfg, {"synth.num_scenes": int(num_scenes)})
        scenes = f"0-{int(num_scenes) - 1}"
    return with_overrides(cfg, root=out / "graspnet", store=out / "store.zarr", scenes=scenes, cameras=cameras,
                          workers=workers, scheduler=scheduler, synth_out=out / "graspnet")

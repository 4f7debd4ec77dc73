"""The demo job (`gtg-data demo`, `make demo`): synthesize scenes -> build a store with the demo recipe.

The recipe has one source, pipelines/demo.toml. The package ships it as gtg_data/recipes/demo.toml, a link
to that file in a source checkout and a copy of it in a wheel (package data), so an installed gtg-data
finds the same recipe.
"""

from __future__ import annotations

import logging
from importlib import resources
from pathlib import Path

import gtg_data
from gtg_data.config import override
from gtg_data.pipeline.config import PipelineConfig, load_recipe, with_overrides

log = logging.getLogger(__name__)


def pipelines_dir() -> Path:
    """The recipes folder of the source checkout (absent in an installed wheel)."""
    return Path(gtg_data.__file__).resolve().parents[1] / "pipelines"


def packaged_recipe_path(name: str = "demo.toml") -> Path:
    """The recipe as the package ships it (gtg_data/recipes/NAME)."""
    return Path(str(resources.files("gtg_data") / "recipes" / name))


def demo_recipe() -> tuple[PipelineConfig, str]:
    """The demo recipe and the file it was read from: pipelines/demo.toml of a checkout, else the package's."""
    path = pipelines_dir() / "demo.toml"
    if not path.is_file():
        path = packaged_recipe_path("demo.toml")
    return load_recipe(path), str(path)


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

"""A verb loads only what it uses: the CLI's entry point and its parser import no heavy library."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

HEAVY = ("torch", "open3d", "dask", "zarr", "matplotlib", "mujoco", "numba", "trimesh", "scipy", "pyarrow")
REPO = Path(__file__).resolve().parents[1]


def _modules_after(code: str) -> list[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    script = code + f"\nimport json, sys\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_building_the_whole_parser_imports_no_heavy_library():
    assert _modules_after("import gtg_data.cli.main as m\nm.build_parser()") == []


def test_help_of_every_verb_imports_no_heavy_library():
    code = ("import contextlib, io\nimport gtg_data.cli.main as m\n"
            "for v in m.verb_names():\n"
            "    with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
            "        m.main([v.replace('_', '-'), '--help'])")
    assert _modules_after(code) == []


def test_make_sdf_defaults_are_graspnets():
    from gtg_data.cli import make_sdf
    from gtg_data.graspnet.sdf import SDF_DIM, SDF_PADDING

    assert (make_sdf.SDF_DIM_DEFAULT, make_sdf.SDF_PADDING_DEFAULT) == (SDF_DIM, SDF_PADDING)


def test_predict_imports_no_training_loader_or_store():
    """The predict verb's run-time imports (the Predictor) stay clear of training, the loader and zarr."""
    mods = _modules_after("from gtg_data.predict import Predictor\nfrom gtg_data.graspnet import load_frame_dir\n"
                          "import gtg_data.train.provenance")
    assert "zarr" not in mods and "dask" not in mods and "matplotlib" not in mods

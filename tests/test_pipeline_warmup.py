"""A pipeline worker's start-up (stages.warm_up, jit.load_cached_kernels) and the kernel threads of a unit.

A worker prepares itself once, before units are handed out: the libraries the real stages import on first use
and their compiled kernels from numba's cache, so its first unit costs what every later one does; each unit
runs its parallel kernels on `[run] kernel_threads` threads (1: one core a unit, as workers are one process
per core).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

from gtg_data.jit import kernel_threads
from gtg_data.pipeline import PipelineConfig
from gtg_data.pipeline.config import RunConfig
from gtg_data.pipeline.tasks import UnitJob, run_task
from gtg_data.pipeline.units import Unit

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, *args: str) -> str:
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT, timeout=900,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr[-4000:]
    return out.stdout.strip().splitlines()[-1]


# --------------------------------------------------------------------------------------------- kernel threads


def test_kernel_threads_sets_the_count_inside_and_restores_it():
    before = numba.get_num_threads()
    with kernel_threads(1) as n:
        assert n == 1 and numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    with kernel_threads(0) as n:  # 0 / None: as it is
        assert n == before == numba.get_num_threads()
    with pytest.raises(RuntimeError), kernel_threads(1):
        raise RuntimeError("a failing unit")
    assert numba.get_num_threads() == before  # restored on errors too


def _threads_seen(unit, job):
    return numba.get_num_threads()


@pytest.mark.parametrize("threads", [1, 0])
def test_a_task_runs_its_kernels_on_the_recipes_kernel_threads(threads):
    cfg = PipelineConfig(run=RunConfig(kernel_threads=threads))
    job = UnitJob(cfg=cfg, root="unused", store="unused", candidate_config_hash="c", label_config_hash="l")
    before = numba.get_num_threads()
    seen = run_task((Unit(scene=0, camera="kinect", frame=0), _threads_seen), job=job)
    assert seen == (1 if threads else before)
    assert numba.get_num_threads() == before
    assert PipelineConfig().run.kernel_threads == 1  # the default: one core a unit


def test_kernel_threads_must_not_be_negative():
    with pytest.raises(ValueError, match="kernel_threads"):
        RunConfig(kernel_threads=-1)


# ------------------------------------------------------------------------------------------ cached kernels

_FILL_CACHE = """
import numpy as np
from gtg_data.geometry import column_bounds
column_bounds(np.zeros((5, 3)))
print("ok")
"""

_LOAD_CACHED = """
import json, numpy as np
from gtg_data import geometry
from gtg_data.jit import load_cached_kernels
loaded = load_cached_kernels(["gtg_data.geometry"])
before = len(geometry._bounds_kernel.overloads)
geometry.column_bounds(np.zeros((5, 3)))
print(json.dumps([loaded, before, len(geometry._bounds_kernel.overloads)]))
"""


def test_load_cached_kernels_loads_before_the_first_call():
    _python(_FILL_CACHE)  # this machine's cache holds the float64 overload
    loaded, before, after = json.loads(_python(_LOAD_CACHED))
    assert loaded >= 1 and before >= 1
    assert after == before  # the call found its overload already loaded: nothing loaded or compiled at the call


_UNIT = """
import json, sys
from gtg_data.config import override
from gtg_data.pipeline import stages
from gtg_data.pipeline.config import load_recipe

root, warm = sys.argv[1], sys.argv[2] == "warm"
cfg = override(load_recipe("pipelines/graspnet-gtg2.toml"), {"candidates.gpg.num_samples": 60})
if warm:
    stages.warm_up(stages.DEFAULT_STAGES)
libraries = sorted(m for m in ("cv2", "open3d", "trimesh") if m in sys.modules)
from numba.core.registry import CPUDispatcher

def overloads():
    return {f"{m}.{k}": len(v.overloads) for m, mod in list(sys.modules.items()) if m.startswith("gtg_data")
            for k, v in list(vars(mod).items()) if isinstance(v, CPUDispatcher)}

start = overloads()
frame = stages.load_frame(root, 0, "kinect", 0)
cands = stages.make_candidates(frame, cfg, 1)
stages.make_labels(cands.grasps, frame, root, cfg)
stages.make_graphs(stages.scene_points(frame, cfg), cands.grasps, cfg)
new = sorted(k for k, v in overloads().items() if v != start.get(k, 0))
print(json.dumps({"libraries": libraries, "new": new, "candidates": len(cands)}))
"""


def test_warm_up_prepares_every_library_and_kernel_a_unit_uses(synth_root):
    cold = json.loads(_python(_UNIT, str(synth_root), "cold"))  # also fills this machine's kernel cache
    assert cold["candidates"] > 0 and cold["new"]  # a cold process loads kernels in its first unit
    warm = json.loads(_python(_UNIT, str(synth_root), "warm"))
    assert warm["libraries"] == ["cv2", "open3d", "trimesh"]
    assert warm["new"] == []  # every kernel of the unit was loaded by the warm-up
    assert warm["candidates"] == cold["candidates"]


_FAKE_WARM_UP = """
import json, sys
from gtg_data.pipeline import stages
from gtg_data.testing.pipeline import FAKE_STAGES
stages.warm_up(FAKE_STAGES)
print(json.dumps(sorted(m for m in ("open3d", "trimesh") if m in sys.modules)))
"""


def test_warm_up_of_injected_stages_loads_nothing_of_the_real_ones():
    assert json.loads(_python(_FAKE_WARM_UP)) == []

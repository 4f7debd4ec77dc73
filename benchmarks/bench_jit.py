"""Benchmark of numba's compile cost for the candidates-stage kernels: cold (empty cache) vs cached.

Each kernel group is called once on small seeded data in a fresh Python process, first with an empty
`NUMBA_CACHE_DIR` (numba compiles and writes the cache), then in another fresh process with that cache
(numba loads the machine code), then a second time in the same process (already compiled: the plain
call cost, the baseline). Only the first call is timed, not the imports. Groups:

- voxel: `geometry.voxel_downsample_mean` (bounds + hash-grid sums);
- normals: `candidates.normals.radius_normals` on a random cloud and on a regular grid (the distance-tie
  path as well);
- hand_search: `candidates.generate_gpg` on a small cloud (the compiled finger-placement search).

Run: python benchmarks/bench_jit.py
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchjson import add_json_arg, write_json  # noqa: E402

GROUPS = ("voxel", "normals", "hand_search")
KEYS = tuple(f"{g}_{k}" for g in GROUPS for k in ("cold_s", "cached_s", "warm_s")) + ("total_cold_s", "total_cached_s")
REPO = Path(__file__).resolve().parent.parent

# Runs in the child: times the first and second call of each group, prints one JSON line.
CHILD = r"""
import json, sys, time
import numpy as np

def voxel():
    from gtg_data.geometry import voxel_downsample_mean
    pts = np.random.default_rng(0).uniform(-0.2, 0.2, (5000, 3)).astype(np.float32)
    return lambda: voxel_downsample_mean(pts, 0.005)

def normals():
    import open3d  # noqa: F401  (imported before the timing: the tie path queries its KD-tree)
    from gtg_data.candidates import normals as nm
    nm.TIE_LIST_MAX = 10**9
    rnd = np.random.default_rng(1).uniform(0, 0.1, (2000, 3))
    g = np.arange(12) * 0.004
    grid = np.stack(np.meshgrid(g, g, [0.0]), axis=-1).reshape(-1, 3)
    return lambda: (nm.radius_normals(rnd, 0.03), nm.radius_normals(grid, 0.03))

def hand_search():
    from gtg_data.candidates import GPGConfig, generate_gpg
    from gtg_data.candidates.cloud import PreparedCloud
    rng = np.random.default_rng(2)
    d = rng.normal(size=(3000, 3))
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    cloud = PreparedCloud(0.03 * n + [0, 0, 0.5], n)
    return lambda: generate_gpg(cloud, GPGConfig(num_samples=30), seed=0)

out = {}
for name in sys.argv[1:]:
    call = globals()[name]()
    t = time.perf_counter(); call(); first = time.perf_counter() - t
    t = time.perf_counter(); call(); second = time.perf_counter() - t
    out[name] = [first, second]
print(json.dumps(out))
"""


def run_child(cache: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run([sys.executable, "-c", CHILD, *GROUPS], env=env, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_json_arg(ap)
    args = ap.parse_args()
    fig = {}
    with tempfile.TemporaryDirectory(prefix="gtg-numba-cache-") as cache:
        cold = run_child(cache)
        cached = run_child(cache)
    for g in GROUPS:
        fig[f"{g}_cold_s"], fig[f"{g}_warm_s"] = cold[g]
        fig[f"{g}_cached_s"] = cached[g][0]
        print(f"{g:12s}: first call cold (compiles) {cold[g][0]:7.2f} s, cached (loads) {cached[g][0]:6.3f} s, "
              f"compiled call {cold[g][1] * 1000:7.1f} ms")
    fig["total_cold_s"] = sum(cold[g][0] for g in GROUPS)
    fig["total_cached_s"] = sum(cached[g][0] for g in GROUPS)
    print(f"all groups  : cold {fig['total_cold_s']:.1f} s, cached {fig['total_cached_s']:.2f} s "
          f"(fresh processes, NUMBA_CACHE_DIR emptied first)")
    write_json(args.json, "jit", fig, KEYS)


if __name__ == "__main__":
    main()

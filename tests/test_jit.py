"""gtg_data.jit: compiled kernels leave torch's thread count alone (numba's OpenMP pool shares torch's runtime)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import json, numpy as np, torch
torch.set_num_threads(1)
(torch.ones(256, 256) @ torch.ones(256, 256)).sum()      # torch has run on its OpenMP threads
from gtg_data.model.maxops import _segment_max_arg   # a parallel kernel module, imported after the setting
v = np.random.default_rng(0).random((50, 4), dtype=np.float32)
ptr = np.array([0, 20, 50], np.int64)
out, arg = np.empty((2, 4), np.float32), np.empty((2, 4), np.int32)
_segment_max_arg(v, ptr, out, arg)                    # the first parallel launch starts numba's pool
first = torch.get_num_threads()
torch.set_num_threads(1)
_segment_max_arg(v, ptr, out, arg)
print(json.dumps([first, torch.get_num_threads()]))
"""


def test_parallel_kernels_keep_torch_threads():
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, cwd=ROOT, timeout=600,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [1, 1]

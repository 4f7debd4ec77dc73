"""gtg_data.open3d_import: Open3D without its plotly/dash viewer until that is used, and the viewer still works."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import json, sys
import numpy as np
from gtg_data.open3d_import import load_open3d
o3d = load_open3d()
before = sorted(m for m in ("dash", "plotly") if m in sys.modules)
pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.random.default_rng(0).random((40, 3))))
fig = o3d.visualization.get_plotly_fig([pcd])           # the deferred viewer, loaded by this first call
import open3d.visualization.draw_plotly as real
print(json.dumps({"before": before, "after": sorted(m for m in ("dash", "plotly") if m in sys.modules),
                  "figure": type(fig).__name__, "same": load_open3d() is o3d,
                  "real_module": not getattr(real, "_gtg_deferred", False) and hasattr(real, "get_plotly_fig")}))
"""


def test_open3d_imports_without_its_viewer_and_the_viewer_loads_on_first_use():
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, cwd=ROOT, timeout=600,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["before"] == []  # plotly and dash not imported by Open3D's import
    assert got["after"] == ["dash", "plotly"] and got["figure"] == "Figure"
    assert got["same"] and got["real_module"]

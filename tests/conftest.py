"""Shared session fixtures (owned by the graspnet/synth area; keep them stable and fast).

- ``shared_dir``: Path of the ``shared/`` folder beside the checkout
  (``Path(__file__).resolve().parents[2] / "shared"``); the test is skipped when it is absent.
- ``graspnet_example_dir``: ``shared/data/graspnet_example`` (the real lone Kinect frame); skips when absent.
- ``synth_root``: Path of a small synthesized GraspNet root, built once per session with
  ``synthesize(root, num_scenes=2, frames=2, seed=0, cameras=("kinect", "realsense"), noise=False,
  config=SYNTH_FIXTURE_CONFIG)``: scenes 0 and 1, both cameras, frames 0 and 1, exact depth (no sensor
  noise), 5-6 objects per scene, models under models/XXX/ (textured.sdf at sdf_dim 32, not GraspNet's 100,
  to stay fast). Treat it as read-only: copy it
  (``shutil.copytree``) before writing into it. Built in about 10 s.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from gtg_data.synth import SynthConfig, synthesize

# scoring: one fixed plan in the tests (no first-use measurement, nothing written under the user's cache);
# tests/test_scorer.py measures explicitly. Subprocesses (CLI tests) inherit it.
os.environ.setdefault("GTG_DATA_SCORING", "flat:64")

SHARED = Path(__file__).resolve().parents[2] / "shared"
SYNTH_FIXTURE_CONFIG = SynthConfig(sdf_dim=32, min_objects=5, max_objects=6)  # 5-6 objects per scene
SYNTH_FIXTURE_KWARGS = dict(num_scenes=2, frames=2, seed=0, cameras=("kinect", "realsense"), noise=False)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"shared folder {SHARED} not present")
    return SHARED


@pytest.fixture(scope="session")
def graspnet_example_dir(shared_dir) -> Path:
    d = shared_dir / "data" / "graspnet_example"
    if not (d / "meta.mat").is_file():
        pytest.skip(f"example frame {d} not present")
    return d


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth_root")
    synthesize(root, config=SYNTH_FIXTURE_CONFIG, **SYNTH_FIXTURE_KWARGS)
    return root


def pytest_collection_modifyitems(config, items):
    """`-m cuda` tests need a GPU: skipped (with the reason) where torch sees none."""
    cuda_items = [item for item in items if item.get_closest_marker("cuda")]
    if not cuda_items:
        return
    import torch

    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs a CUDA GPU (torch.cuda.is_available() is False)")
    for item in cuda_items:
        item.add_marker(skip)


@pytest.fixture(scope="session")
def s3_server():
    """One moto S3 server on 127.0.0.1 for the session's S3 tests (gtg_data.testing.s3); each test makes its bucket."""
    from gtg_data.testing.s3 import S3Server

    with S3Server() as srv:
        yield srv


@pytest.fixture
def s3(s3_server, monkeypatch):
    """The server with its client environment set in this process (inherited by subprocesses), its request
    counts reset and no injected faults; serving again after the test (a fault test may stop it)."""
    for k, v in s3_server.env().items():
        monkeypatch.setenv(k, v)
    s3_server.clear_faults()
    s3_server.reset_counts()
    yield s3_server
    s3_server.clear_faults()
    s3_server.start()


"""A training run folder as inference reads it: its ensemble.json, its members, the device.

Kept apart from gtg_data.train (which imports the loader and the store) so loading a run for inference
imports only the model; torch is imported only where checkpoints are read or a CUDA device is asked about,
so the torch-free scoring path (gtg_data.model.export) can read ensemble.json without it."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from gtg_data.errors import CheckpointError, GtgDataError
from gtg_data.formats import ENSEMBLE

ENSEMBLE_FORMAT, ENSEMBLE_VERSION = ENSEMBLE.name, ENSEMBLE.version  # gtg_data/formats.py
ENSEMBLE_JSON = "ensemble.json"


def cuda_possible() -> bool:
    """Whether this machine may have a CUDA GPU, decided without importing torch: torch already loaded and
    reporting one, or (Linux) an NVIDIA driver present; elsewhere torch is asked."""
    if "torch" in sys.modules:
        return sys.modules["torch"].cuda.is_available()
    if sys.platform.startswith("linux"):
        return os.path.exists("/proc/driver/nvidia/version") or os.path.exists("/dev/nvidia0")
    return sys.platform != "darwin"  # Windows and others: torch decides (imported by resolve_device)


def resolve_device_name(device: str) -> str:
    """resolve_device as a string, without importing torch when the answer is the CPU."""
    if device == "cpu" or (device == "auto" and not cuda_possible()):
        return "cpu"
    return str(resolve_device(device))


def resolve_device(device: str):
    """"auto" -> CUDA when available, else CPU; "cuda" without a GPU is an error."""
    import torch

    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} requested but CUDA is not available")
    return torch.device(device)


def read_ensemble_json(path) -> dict:
    """The ensemble.json of a training run (the run folder or the file itself), format-checked."""
    path = Path(path)
    if path.is_dir():
        path = path / ENSEMBLE_JSON
    expects = "--model expects a training run folder (holding ensemble.json) or its ensemble.json"
    if not path.is_file():
        raise GtgDataError(f"{path}: no ensemble.json ({expects}; train with `gtg-data train STORE --out DIR`)")
    try:
        m = json.loads(path.read_text())
    except UnicodeDecodeError:
        hint = " (a member checkpoint: pass its training run folder)" if path.suffix == ".pt" else ""
        raise GtgDataError(f"{path}: not an ensemble.json but a binary file{hint}; {expects}") from None
    except json.JSONDecodeError as exc:
        raise GtgDataError(f"{path}: not valid JSON ({exc}); {expects}") from exc
    if not isinstance(m, dict):
        raise GtgDataError(f"{path}: not an ensemble.json (a JSON {type(m).__name__}); {expects}")
    if m.get("format") != ENSEMBLE_FORMAT:
        raise GtgDataError(f"{path}: format {m.get('format')!r} is not {ENSEMBLE_FORMAT!r}")
    if m.get("version") != ENSEMBLE_VERSION:
        raise GtgDataError(f"{path}: ensemble.json version {m.get('version')} is not {ENSEMBLE_VERSION}")
    m["_dir"] = str(path.parent)
    return m


def load_trained_ensemble(path, *, map_location="cpu", members=None):
    """The Ensemble of a training run (best checkpoint of every member, or of the listed member indices)."""
    from gtg_data.model.checkpoint import load_model
    from gtg_data.model.ensemble import Ensemble

    m = read_ensemble_json(path)
    base = Path(m["_dir"])
    entries = [e for e in m["members"] if members is None or e["index"] in set(members)]
    if not entries:
        raise GtgDataError(f"{base}: no member {members} in its ensemble.json (has {[e['index'] for e in m['members']]})")
    arch = m["architecture"]
    files = [member_checkpoint(base, e) for e in entries]
    models = [load_model(f, expect_arch=arch, map_location=map_location) for f in files]
    ens = Ensemble(models).eval()
    ens.sources = [f"member_{e['index']}: {f}" for e, f in zip(entries, files)]
    return ens


def member_checkpoint(base, entry) -> Path:
    """The checkpoint file of a member entry of ensemble.json, which must resolve inside the run folder `base`
    (no absolute path, no `..` out of it, no symlink out of it): an ensemble.json never makes gtg-data open
    another file. CheckpointError naming the ensemble.json and the entry otherwise."""
    base = Path(base)
    where = base / ENSEMBLE_JSON
    name = entry.get("checkpoint") if isinstance(entry, dict) else None
    member = entry.get("index", "?") if isinstance(entry, dict) else "?"
    if not isinstance(name, str) or not name:
        raise CheckpointError(where, f"member {member}: no checkpoint path (got {name!r})")
    if Path(name).is_absolute() or not (base / name).resolve().is_relative_to(base.resolve()):
        raise CheckpointError(where, f"member {member}: checkpoint {name!r} resolves outside the run folder "
                                     f"{base}; an ensemble's checkpoints must lie inside its folder")
    return base / name

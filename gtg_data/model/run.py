"""A training run folder as inference reads it: the ensemble manifest, its members, the device.

Kept apart from gtg_data.train (which imports the loader and the store) so loading a run for inference
imports only torch and the model."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from gtg_data.errors import CheckpointError, GtgDataError
from gtg_data.model.checkpoint import load_model

MANIFEST_FORMAT = "gtg-data/ensemble"
MANIFEST_VERSION = 1
MANIFEST_FILE = "ensemble.json"


def resolve_device(device: str) -> torch.device:
    """"auto" -> CUDA when available, else CPU; "cuda" without a GPU is an error."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} requested but CUDA is not available")
    return torch.device(device)


def read_manifest(path) -> dict:
    """An ensemble manifest (the run folder or its ensemble.json), format-checked."""
    path = Path(path)
    if path.is_dir():
        path = path / MANIFEST_FILE
    expects = "--model expects a training run folder (holding ensemble.json) or its ensemble.json"
    if not path.is_file():
        raise GtgDataError(f"{path}: no ensemble manifest ({expects}; train with `gtg-data train STORE --out DIR`)")
    try:
        m = json.loads(path.read_text())
    except UnicodeDecodeError:
        hint = " (a member checkpoint: pass its training run folder)" if path.suffix == ".pt" else ""
        raise GtgDataError(f"{path}: not an ensemble manifest but a binary file{hint}; {expects}") from None
    except json.JSONDecodeError as exc:
        raise GtgDataError(f"{path}: not valid JSON ({exc}); {expects}") from exc
    if not isinstance(m, dict):
        raise GtgDataError(f"{path}: not an ensemble manifest (a JSON {type(m).__name__}); {expects}")
    if m.get("format") != MANIFEST_FORMAT:
        raise GtgDataError(f"{path}: format {m.get('format')!r} is not {MANIFEST_FORMAT!r}")
    if m.get("version") != MANIFEST_VERSION:
        raise GtgDataError(f"{path}: manifest version {m.get('version')} is not {MANIFEST_VERSION}")
    m["_dir"] = str(path.parent)
    return m


def load_trained_ensemble(path, map_location="cpu", members=None):
    """The Ensemble of a training run (best checkpoint of every member, or of the listed member indices)."""
    from gtg_data.model.ensemble import Ensemble

    m = read_manifest(path)
    base = Path(m["_dir"])
    entries = [e for e in m["members"] if members is None or e["index"] in set(members)]
    if not entries:
        raise GtgDataError(f"{base}: no member {members} in the manifest (has {[e['index'] for e in m['members']]})")
    arch = m["architecture"]
    files = [member_checkpoint(base, e) for e in entries]
    models = [load_model(f, expect_arch=arch, map_location=map_location) for f in files]
    ens = Ensemble(models).eval()
    ens.sources = [f"member_{e['index']}: {f}" for e, f in zip(entries, files)]
    return ens


def member_checkpoint(base, entry) -> Path:
    """The checkpoint file of a manifest member entry, which must resolve inside the run folder `base`
    (no absolute path, no `..` out of it, no symlink out of it): a manifest never makes gtg-data open
    another file. CheckpointError naming the manifest and the entry otherwise."""
    base = Path(base)
    where = base / MANIFEST_FILE
    name = entry.get("checkpoint") if isinstance(entry, dict) else None
    member = entry.get("index", "?") if isinstance(entry, dict) else "?"
    if not isinstance(name, str) or not name:
        raise CheckpointError(where, f"member {member}: no checkpoint path (got {name!r})")
    if Path(name).is_absolute() or not (base / name).resolve().is_relative_to(base.resolve()):
        raise CheckpointError(where, f"member {member}: checkpoint {name!r} resolves outside the run folder "
                                     f"{base}; a manifest's checkpoints must lie inside its folder")
    return base / name

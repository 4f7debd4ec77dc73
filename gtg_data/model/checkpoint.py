"""Checkpoints of GtGNet models: torch.save of plain dicts (tensors, numbers, strings), loaded weights_only.

A checkpoint records its format name and version and the architecture; loading one of another format,
version or architecture is refused with an error naming the mismatch.
"""

from __future__ import annotations

from pathlib import Path

import torch

from gtg_data.config import from_dict
from gtg_data.errors import CheckpointError, GtgDataError
from gtg_data.files import atomic_path
from gtg_data.formats import CHECKPOINT
from gtg_data.model.ensemble import Ensemble
from gtg_data.model.net import GtGNet, GtGNetConfig

CHECKPOINT_FORMAT, CHECKPOINT_VERSION = CHECKPOINT.name, CHECKPOINT.version  # gtg_data/formats.py


def save_checkpoint(path: str | Path, model: GtGNet, **extra) -> None:
    """Write model weights + architecture (+ extra plain entries: optimizer state, epoch, metrics...)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "arch": model.arch(),
            "state_dict": model.state_dict(), **extra}
    with atomic_path(path) as tmp:  # a crash never leaves a half-written checkpoint
        torch.save(blob, tmp)


def read_checkpoint(path: str | Path, *, map_location="cpu") -> dict:
    """The checkpoint dict, after checking format and version (weights_only: no arbitrary pickles)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, "checkpoint file not found")
    try:
        blob = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt or pickled files
        raise CheckpointError(path, f"not a readable weights-only checkpoint ({exc.__class__.__name__}: "
                                    f"{str(exc).splitlines()[0] if str(exc) else ''})") from exc
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        got = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(path, f"format {got!r} is not {CHECKPOINT_FORMAT!r}")
    if blob.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(path, f"format version {blob.get('version')} is not supported "
                                    f"(this gtg-data reads version {CHECKPOINT_VERSION})")
    return blob


def check_finite(path: str | Path, tensors, what: str, *, action: str = "refusing to load this member") -> None:
    """CheckpointError naming `path` and the first floating tensor (nested dicts/lists walked, e.g. an
    optimizer state) that holds NaN or inf: such a checkpoint would poison every later step silently."""
    stack = [("", tensors)]
    while stack:
        name, t = stack.pop()
        if isinstance(t, dict):
            stack.extend((f"{name}.{k}" if name else str(k), v) for k, v in reversed(list(t.items())))
        elif isinstance(t, (list, tuple)):
            stack.extend((f"{name}[{i}]", v) for i, v in reversed(list(enumerate(t))))
        elif torch.is_tensor(t) and t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise CheckpointError(path, f"{what} {name!r} hold {int((~torch.isfinite(t)).sum())} non-finite "
                                        f"value(s) (NaN/inf): {action}")


def load_model(path: str | Path, *, expect_arch: dict | None = None, map_location="cpu") -> GtGNet:
    """A GtGNet from a checkpoint; `expect_arch` (a model.arch() dict) must match when given."""
    blob = read_checkpoint(path, map_location=map_location)
    arch = dict(blob.get("arch") or {})
    if arch.get("name") != "GtGNet":
        raise CheckpointError(path, f"architecture {arch.get('name')!r} is not 'GtGNet'")
    if expect_arch is not None and arch != expect_arch:
        diff = sorted(k for k in set(arch) | set(expect_arch) if arch.get(k) != expect_arch.get(k))
        raise CheckpointError(path, "architecture mismatch in " + ", ".join(
            f"{k}: checkpoint {arch.get(k)!r} vs expected {expect_arch.get(k)!r}" for k in diff))
    arch.pop("name")
    try:
        config = from_dict(GtGNetConfig, arch, source=str(path))
    except GtgDataError as exc:
        raise CheckpointError(path, f"architecture not understood: {exc}") from exc
    model = GtGNet(config)
    try:
        model.load_state_dict(blob["state_dict"])
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(path, f"weights do not fit architecture {model.arch()}: {str(exc).splitlines()[0]}") from exc
    check_finite(path, blob["state_dict"], "weights")
    model.eval()
    return model


def load_ensemble(paths, *, map_location="cpu") -> Ensemble:
    """An Ensemble from member checkpoints (all of one architecture)."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("no checkpoint given for the ensemble")
    first = load_model(paths[0], map_location=map_location)
    models = [first] + [load_model(p, expect_arch=first.arch(), map_location=map_location) for p in paths[1:]]
    ens = Ensemble(models).eval()
    ens.sources = [str(p) for p in paths]
    return ens

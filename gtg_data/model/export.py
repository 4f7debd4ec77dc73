"""A training run's scoring export: its members' inference weights as NumPy arrays, so scoring needs no torch.

``scoring_weights.npz`` beside the run's ensemble.json (schemas/README.md, format gtg-data/scoring-weights):
every member's layers with BatchNorm folded into the Linear before it, as float32 (in, out) matrices and
bias vectors, plus a ``meta`` entry (UTF-8 JSON: format, version, architecture, and per member its index,
checkpoint path and the SHA-256 of that checkpoint file). A checkpoint whose hash no longer matches makes the
export stale: it is rebuilt from the checkpoints (which needs torch, once). `gtg-data train` writes it at
the end of training; a Predictor creates it at first load when it is missing or stale, beside the run when
that folder is writable, else in ``$XDG_CACHE_HOME/gtg-data/scoring-weights/``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gtg_data.errors import GtgDataError
from gtg_data.formats import SCORING_WEIGHTS

log = logging.getLogger(__name__)

EXPORT_FORMAT, EXPORT_VERSION = SCORING_WEIGHTS.name, SCORING_WEIGHTS.version  # gtg_data/formats.py
EXPORT_FILE = "scoring_weights.npz"


@dataclass(frozen=True, kw_only=True)
class ScoringWeights:
    """Inference weights of an ensemble's members: `members[i]` maps layer names (enc.J.w, conv.J.w_l, ...) to
    float32 arrays, BatchNorm folded; `indices` are the members' indices in the run."""

    arch: dict
    members: list = field(default_factory=list)
    indices: list = field(default_factory=list)
    sources: list = field(default_factory=list)

    @classmethod
    def from_ensemble(cls, ensemble) -> ScoringWeights:
        """The folded weights of a (torch) Ensemble's members."""
        models = list(ensemble.models)
        if any(m.arch() != models[0].arch() for m in models):
            raise ValueError("a scoring export needs members of one architecture")
        return cls(arch=models[0].arch(), members=[member_arrays(m) for m in models],
                   indices=list(range(len(models))), sources=list(getattr(ensemble, "sources", []) or []))

    def select(self, members) -> ScoringWeights:
        """Only the members whose run indices are listed (None: all)."""
        if members is None:
            return self
        want = set(int(i) for i in members)
        keep = [j for j, i in enumerate(self.indices) if i in want]
        return ScoringWeights(arch=self.arch, members=[self.members[j] for j in keep],
                              indices=[self.indices[j] for j in keep],
                              sources=[self.sources[j] for j in keep] if len(self.sources) == len(self.indices) else [])


def member_arrays(model) -> dict[str, np.ndarray]:
    """One GtGNet's inference layers as float32 arrays, BatchNorm folded (torch; (in, out) matrices)."""
    import torch

    from gtg_data.model.fused import fold_bn

    def arr(t):
        return np.ascontiguousarray(t.detach().cpu().numpy(), np.float32)

    out = {}
    with torch.no_grad():
        for j, (lin, bn) in enumerate(zip(model.enc_lin, model.enc_bn)):
            w, b = fold_bn(lin, bn)
            out[f"enc.{j}.w"], out[f"enc.{j}.b"] = arr(w), arr(b)
        for j, conv in enumerate(model.convs):
            out[f"conv.{j}.w_l"], out[f"conv.{j}.w_r"] = arr(conv.lin_l.weight.t()), arr(conv.lin_r.weight.t())
            out[f"conv.{j}.b"] = arr(conv.lin_l.bias)
        out["ew.a.w"], out["ew.a.b"] = arr(model.ew_a.weight.t()), arr(model.ew_a.bias)
        out["ew.b.w"], out["ew.b.b"] = arr(model.ew_b.weight.t()), arr(model.ew_b.bias)
        for j, (lin, bn) in enumerate(zip(model.pred_lin, model.pred_bn)):
            w, b = fold_bn(lin, bn)
            out[f"pred.{j}.w"], out[f"pred.{j}.b"] = arr(w), arr(b)
        out["out.w"], out["out.b"] = arr(model.pred_out.weight.t()), arr(model.pred_out.bias)
    return out


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def user_cache_dir() -> Path:
    """Where exports of read-only runs go: ``$XDG_CACHE_HOME/gtg-data/scoring-weights``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gtg-data" / "scoring-weights"


def cached_export_path(run_dir) -> Path:
    """The user-cache export file of a run folder (named by a hash of its resolved path)."""
    key = hashlib.sha256(str(Path(run_dir).resolve()).encode()).hexdigest()[:20]
    return user_cache_dir() / f"{key}.npz"


def write_export(path, weights: ScoringWeights, members_meta: list[dict]) -> Path:
    """Write `weights` (with per-member index/checkpoint/sha256 records) atomically to `path`."""
    from gtg_data.files import atomic_path

    path = Path(path)
    meta = {"format": EXPORT_FORMAT, "version": EXPORT_VERSION, "arch": weights.arch, "members": members_meta}
    arrays = {"meta": np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)}
    for i, m in zip(weights.indices, weights.members):
        arrays.update({f"m{i}.{name}": a for name, a in m.items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return path


def read_export(path) -> tuple[dict, ScoringWeights]:
    """(meta, ScoringWeights) of an export file; GtgDataError naming the file when it is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(bytes(data.pop("meta")).decode())
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as exc:
        raise GtgDataError(f"{path}: not a readable scoring export ({exc.__class__.__name__}: {exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        raise GtgDataError(f"{path}: format {meta.get('format') if isinstance(meta, dict) else meta!r} is not "
                           f"{EXPORT_FORMAT!r}")
    if meta.get("version") != EXPORT_VERSION:
        raise GtgDataError(f"{path}: scoring export version {meta.get('version')} is not {EXPORT_VERSION}")
    indices = [int(m["index"]) for m in meta["members"]]
    members = []
    for i in indices:
        prefix = f"m{i}."
        arrays = {k[len(prefix):]: np.ascontiguousarray(v, np.float32) for k, v in data.items() if k.startswith(prefix)}
        bad = [k for k, v in arrays.items() if not np.isfinite(v).all()]
        if bad:
            raise GtgDataError(f"{path}: member {i}'s {bad[0]} holds non-finite values")
        members.append(arrays)
    weights = ScoringWeights(arch=meta["arch"], members=members, indices=indices,
                             sources=[f"member_{m['index']}: {m['checkpoint']}" for m in meta["members"]])
    return meta, weights


def _expected_members(run_dir: Path, ensemble_json: dict) -> list[dict]:
    """Per member of ensemble.json: index, checkpoint (as recorded) and the SHA-256 of the file now."""
    from gtg_data.model.run import member_checkpoint

    out = []
    for e in ensemble_json["members"]:
        f = member_checkpoint(run_dir, e)
        if not f.is_file():
            from gtg_data.errors import CheckpointError

            raise CheckpointError(f, "checkpoint file not found")
        out.append({"index": int(e["index"]), "checkpoint": str(e["checkpoint"]), "sha256": file_sha256(f)})
    return out


def _current(path: Path, expected: list[dict], arch: dict) -> ScoringWeights | None:
    """The export at `path` when it exists and matches the run's checkpoints, else None (stale or damaged)."""
    if not path.is_file():
        return None
    try:
        meta, weights = read_export(path)
    except GtgDataError as exc:
        log.warning("%s; rebuilding it from the checkpoints", exc)
        return None
    recorded = sorted((int(m["index"]), m.get("sha256")) for m in meta["members"])
    if recorded != sorted((m["index"], m["sha256"]) for m in expected) or meta.get("arch") != arch:
        log.info("%s is stale (checkpoints changed since it was written); rebuilding it", path)
        return None
    return weights


def export_run(run_dir, *, ensemble_json: dict | None = None) -> Path:
    """Write the scoring export of a training run from its checkpoints (torch): beside ensemble.json when the
    folder is writable, else in the user cache. Returns the file written."""
    from gtg_data.model.run import load_trained_ensemble, read_ensemble_json

    run_dir = Path(run_dir)
    m = ensemble_json if ensemble_json is not None else read_ensemble_json(run_dir)
    expected = _expected_members(run_dir, m)
    ens = load_trained_ensemble(run_dir, map_location="cpu")
    weights = ScoringWeights.from_ensemble(ens)
    weights = ScoringWeights(arch=m["architecture"], members=weights.members,
                             indices=[e["index"] for e in expected], sources=weights.sources)
    target = run_dir / EXPORT_FILE if os.access(run_dir, os.W_OK) else cached_export_path(run_dir)
    try:
        return write_export(target, weights, expected)
    except OSError as exc:
        if target == cached_export_path(run_dir):
            raise
        log.info("cannot write %s (%s); writing the export to the user cache", target, exc)
        return write_export(cached_export_path(run_dir), weights, expected)


def load_scoring_weights(run_dir, *, ensemble_json: dict | None = None, members=None,
                         create: bool = True) -> ScoringWeights | None:
    """The run's ScoringWeights from its export (beside the run, else the user cache), checked against the
    checkpoints' hashes; a missing or stale export is rebuilt when `create` (torch, once), else None."""
    from gtg_data.model.run import read_ensemble_json

    run_dir = Path(run_dir)
    m = ensemble_json if ensemble_json is not None else read_ensemble_json(run_dir)
    expected = _expected_members(run_dir, m)
    for path in (run_dir / EXPORT_FILE, cached_export_path(run_dir)):
        weights = _current(path, expected, m["architecture"])
        if weights is not None:
            break
    else:
        if not create:
            return None
        path = export_run(run_dir, ensemble_json=m)
        log.info("wrote the scoring export %s", path)
        weights = read_export(path)[1]
    picked = weights.select(members)
    if not picked.members:
        raise GtgDataError(f"{run_dir}: no member {members} in its ensemble.json (has {weights.indices})")
    return picked

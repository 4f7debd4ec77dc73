"""Gripper models as data: named boxes in the gripper frame with bounds affine in (w, d, h).

A bound is value = const + W*w + D*d + H*h (w width, d depth, h height of each grasp). Bounds are strict
(open) unless the box lists them as closed. Loaded from the TOML files in gtg_data/grippers/ (or any path),
validated against schemas/gripper.schema.json.

One resolver, `resolve_gripper`, decides which file a gripper spec means (a built-in name first, else a
path); `load_gripper` reads that file once and records the sha256 of the very bytes it parsed
(`Gripper.digest`), so what labels are hashed with is what they are computed with.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from gtg_data.config import parse_toml
from gtg_data.errors import SchemaError
from gtg_data.labels.schema import load_schema, validate

BOUND_NAMES = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")
COEF_NAMES = ("const", "w", "d", "h")
BUILTIN = ("evaluator", "baseline", "full_body")


@dataclass(frozen=True)
class Box:
    """One box: coef (6, 4) rows x_min..z_max, columns const/w/d/h; closed (6,) bool."""

    name: str
    coef: np.ndarray
    closed: np.ndarray

    def bounds(self, w, d, h) -> np.ndarray:
        """(G, 6) bounds of this box for G grasps."""
        w, d, h = (np.asarray(v, np.float64).reshape(-1, 1) for v in (w, d, h))
        c = self.coef
        # explicit affine sum, not a BLAS product: (G,4)x(4,6) gains nothing from threads
        return c[:, 0] + w * c[:, 1] + d * c[:, 2] + h * c[:, 3]

    def volume(self, w, d, h) -> np.ndarray:
        b = self.bounds(w, d, h)
        return np.prod(np.clip(b[:, 1::2] - b[:, 0::2], 0, None), axis=1)


@dataclass(frozen=True)
class Rule:
    """Collision or empty rule: "count" (min_points) or "density" (points per box volume in voxels)."""

    rule: str
    min_points: int = 1
    threshold: float = 0.0
    voxel_size: float = 0.005


@dataclass(frozen=True)
class Gripper:
    name: str
    boxes: tuple[Box, ...]
    inner: Box
    collision: Rule
    empty: Rule
    workspace_rule: str  # "object_aabb" (the evaluator's rule) or "reach" (lossless)
    workspace_margin: float
    source: str
    description: str = ""
    digest: str = ""  # "sha256:<16 hex>" of the TOML bytes it was parsed from (canonical JSON for a dict)

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.boxes)

    def all_bounds(self, w, d, h) -> np.ndarray:
        """(G, B+1, 6): the collision boxes then the inner region, per grasp."""
        w, d, h = (np.asarray(v, np.float64).reshape(-1) for v in (w, d, h))
        return np.stack([b.bounds(w, d, h) for b in (*self.boxes, self.inner)], axis=1)

    def closed_flags(self) -> np.ndarray:
        return np.stack([b.closed for b in (*self.boxes, self.inner)])

    def reach(self, w, d, h) -> np.ndarray:
        """(G,) largest distance of any box corner from the grasp point (bounding sphere radius)."""
        return reach_of_bounds(self.all_bounds(w, d, h))

    def collision_volume(self, w, d, h) -> np.ndarray:
        w, d, h = (np.asarray(v, np.float64).reshape(-1) for v in (w, d, h))
        return sum(b.volume(w, d, h) for b in self.boxes)

    def inner_volume(self, w, d, h) -> np.ndarray:
        w, d, h = (np.asarray(v, np.float64).reshape(-1) for v in (w, d, h))
        return self.inner.volume(w, d, h)

    def decide(self, n_collision, n_inner, *, w, d, h) -> tuple[np.ndarray, np.ndarray]:
        """(collided, empty) bool arrays from the point counts in the collision boxes and the inner region."""
        n_collision = np.asarray(n_collision)
        n_inner = np.asarray(n_inner)
        if self.collision.rule == "count":
            collided = n_collision >= self.collision.min_points
        else:
            vol = self.collision_volume(w, d, h) / self.collision.voxel_size**3
            collided = n_collision / np.maximum(vol, 1e-12) > self.collision.threshold
        if self.empty.rule == "count":
            empty = n_inner < self.empty.min_points
        else:
            vol = self.inner_volume(w, d, h) / self.empty.voxel_size**3
            empty = n_inner / np.maximum(vol, 1e-12) < self.empty.threshold
        return collided, empty


def reach_of_bounds(b: np.ndarray) -> np.ndarray:
    """(G,) largest corner distance from the origin of boxes b (G, B, 6)."""
    ext = np.maximum(np.abs(b[..., 0::2]), np.abs(b[..., 1::2]))  # (G, B, 3)
    return np.sqrt((ext * ext).sum(axis=2)).max(axis=1)


def _box(doc: dict) -> Box:
    coef = np.array([[float(doc[b].get(c, 0.0)) for c in COEF_NAMES] for b in BOUND_NAMES])
    closed = np.array([b in doc.get("closed", []) for b in BOUND_NAMES])
    return Box(doc["name"], coef, closed)


def _rule(doc: dict, source, key: str) -> Rule:
    if doc["rule"] == "count":
        if "min_points" not in doc:
            raise SchemaError(source, f"{key}: rule 'count' needs min_points")
        return Rule("count", min_points=int(doc["min_points"]))
    for k in ("threshold", "voxel_size"):
        if k not in doc:
            raise SchemaError(source, f"{key}: rule 'density' needs {k}")
    return Rule("density", threshold=float(doc["threshold"]), voxel_size=float(doc["voxel_size"]))


def content_digest(data: bytes) -> str:
    """How a gripper is identified in label hashes: sha256 of its bytes, 16 hex digits."""
    return "sha256:" + hashlib.sha256(data).hexdigest()[:16]


def gripper_from_dict(doc: dict, source: str | Path = "<dict>", digest: str | None = None) -> Gripper:
    """Validate a gripper document against the schema and build the Gripper.

    `digest` is the content digest of the file the document was read from; without one (a document built
    in code) it is the digest of the document's canonical JSON.
    """
    validate(doc, load_schema("gripper.schema.json"), source)
    ws = doc["workspace"]
    if ws["rule"] == "object_aabb" and "margin" not in ws:
        raise SchemaError(source, "workspace: rule 'object_aabb' needs margin")
    names = [b["name"] for b in doc["boxes"]]
    if len(set(names)) != len(names):
        raise SchemaError(source, f"boxes: names must be unique, got {names}")
    return Gripper(
        name=doc["name"],
        boxes=tuple(_box(b) for b in doc["boxes"]),
        inner=_box(doc["inner"]),
        collision=_rule(doc["collision"], source, "collision"),
        empty=_rule(doc["empty"], source, "empty"),
        workspace_rule=ws["rule"],
        workspace_margin=float(ws.get("margin", 0.0)),
        source=str(source),
        description=doc.get("description", ""),
        digest=digest or content_digest(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()),
    )


_CACHE: dict[str, Gripper] = {}


def resolve_gripper(spec: str | Path) -> Path:
    """The TOML file a gripper spec names: a built-in name ("evaluator", "baseline", "full_body") means the
    packaged gtg_data/grippers/<name>.toml, even when a local file of that name exists (write ./evaluator
    for that); anything else is a path. SchemaError when the file does not exist."""
    key = str(spec)
    if key in BUILTIN:
        return Path(str(resources.files("gtg_data") / "grippers" / f"{key}.toml"))
    path = Path(key)
    if not path.is_file():
        raise SchemaError(path, f"gripper file not found (built-in names: {', '.join(BUILTIN)})")
    return path


def load_gripper(spec: str | Path | Gripper = "evaluator") -> Gripper:
    """A Gripper by built-in name or TOML path (see resolve_gripper); SchemaError if missing or invalid.

    The file is read once; its parsed content and its digest come from the same bytes.
    """
    if isinstance(spec, Gripper):
        return spec
    key = str(spec)
    if key in _CACHE:
        return _CACHE[key]
    path = resolve_gripper(key)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SchemaError(path, f"gripper file unreadable: {exc}") from exc
    gripper = gripper_from_dict(parse_toml(data, path), path, digest=content_digest(data))
    if key in BUILTIN:  # only the packaged files are cached; user files are re-read on every call
        _CACHE[key] = gripper
    return gripper


def gripper_for(spec: str | Path, gripper: Gripper | None = None) -> Gripper:
    """The gripper `spec` (a LabelConfig.gripper) names: `gripper` when given, after checking it is that one,
    else load_gripper(spec).

    A caller that loaded the gripper once (the pipeline driver, the mismatch analysis) passes it beside the
    config that names it; the two must agree, so labels are never computed with one gripper while the
    config (and the hashes and metadata written from it) name another. They agree when `gripper` was read
    from the file `spec` resolves to, or has that file's content digest. ValueError naming both otherwise.
    """
    if gripper is None:
        return load_gripper(spec)
    if not isinstance(gripper, Gripper):
        raise TypeError(f"gripper must be a loaded Gripper, got {type(gripper).__name__}; name the gripper "
                        "model in LabelConfig.gripper instead")
    path = resolve_gripper(spec)
    try:
        same_file = Path(gripper.source).resolve() == path.resolve()
    except OSError:
        same_file = False
    if same_file or (gripper.digest and gripper.digest == _file_digest(path)):
        return gripper
    raise ValueError(f"the loaded gripper {gripper.name!r} (from {gripper.source}, {gripper.digest}) is not the "
                     f"gripper the label config names ({str(spec)!r}: {path}); pass load_gripper(config.gripper) "
                     "or set the config's gripper to the one loaded")


def _file_digest(path: Path) -> str:
    try:
        return content_digest(path.read_bytes())
    except OSError as exc:
        raise SchemaError(path, f"gripper file unreadable: {exc}") from exc


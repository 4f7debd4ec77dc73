"""Signed distance grids in SDFGen's text format (`models/XXX/textured.sdf`, graspnet.md §c.6).

Format: line 1 "nx ny nz", line 2 the object-frame position of cell (0,0,0), line 3 the cell size, then
nx*ny*nz lines of one value each, x fastest and z slowest. Values are metres, negative inside. Cell
(i, j, k) sits at origin + res * (i, j, k).

GraspNet-1Billion's files were made by dex-net's fork of SDFGen (`SDFGen <obj> <dim> <padding>`, called by
dex-net's mesh processor with sdf_dim = 100, sdf_padding = 5): a dim^3 cube whose cell size is the mesh's
largest bounding-box extent / (dim - 2 * padding), centred on the bounding box. `sdf_from_mesh` builds the
same grid with Open3D (exact signed distance within `exact_band` cells of a triangle, the distance carried
outward from that band beyond it, like SDFGen's own sweep). Reading is lazy and cached per process.
"""

from __future__ import annotations

import hashlib
import io
import os
from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from gtg_data.errors import GraspNetFormatError
from gtg_data.jit import kernel
from gtg_data.open3d_import import load_open3d

SDF_DIM = 100  # dex-net mesh processor's sdf_dim (cfg: sdf_dim: 100)
SDF_PADDING = 5  # dex-net mesh processor's sdf_padding (cfg: sdf_padding: 5)
SDF_DECIMALS = 7  # written values: fixed point, 0.1 um (SDFGen prints 6 significant digits)


@dataclass(frozen=True, eq=False, kw_only=True)
class SdfGrid:
    """data (nx, ny, nz) float64 signed distances (m), origin (3,) float64 of cell (0,0,0), cell size res (m).

    float64 as the evaluator parses them: its contact search rejects fits whose quadratic coefficient is below
    1e-10 (§c.8.8), a scale at which float32 rounding of ~1e-3 m values (~1e-10) flips the answer."""

    data: np.ndarray
    origin: np.ndarray
    resolution: float
    source: str = "<memory>"

    def __post_init__(self):
        d = np.asarray(self.data)
        if d.ndim != 3 or min(d.shape) < 2:
            raise ValueError(f"{self.source}: SDF grid must be 3-D with >= 2 cells per axis, got shape {d.shape}")
        if not np.isfinite(self.resolution) or self.resolution <= 0:
            raise ValueError(f"{self.source}: SDF cell size must be > 0, got {self.resolution}")
        object.__setattr__(self, "origin", np.asarray(self.origin, np.float64).reshape(3))
        object.__setattr__(self, "resolution", float(self.resolution))

    @property
    def dims(self) -> tuple[int, int, int]:
        return tuple(int(x) for x in self.data.shape)

    @cached_property
    def content_hash(self) -> str:
        """sha256 (16 hex digits) of dims, origin, cell size and the float64 values: what the contact model sees."""
        h = hashlib.sha256()
        h.update(np.asarray(self.dims, np.int64).tobytes())
        h.update(self.origin.astype(np.float64).tobytes())
        h.update(np.float64(self.resolution).tobytes())
        h.update(np.ascontiguousarray(self.data, np.float64).tobytes())
        return h.hexdigest()[:16]

    def to_grid(self, points: np.ndarray) -> np.ndarray:
        """Object-frame points (..., 3) -> grid coordinates."""
        return (np.asarray(points, np.float64) - self.origin) / self.resolution

    def to_object(self, coords: np.ndarray) -> np.ndarray:
        """Grid coordinates (..., 3) -> object-frame points."""
        return self.origin + self.resolution * np.asarray(coords, np.float64)


# ---------------------------------------------------------------------------------------------- reading


def _header_line(path: Path, lines: list[bytes], i: int, n: int, cast, what: str):
    if i >= len(lines):
        raise GraspNetFormatError(path, f"line {i + 1}: missing ({what})")
    parts = lines[i].split()
    try:
        vals = [cast(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != n:
        raise GraspNetFormatError(path, f"line {i + 1}: expected {what}, got {lines[i][:60]!r}")
    return vals


def read_sdf(path: str | Path) -> SdfGrid:
    """Parse an SDFGen text file into an SdfGrid; GraspNetFormatError naming the file and line when malformed."""
    path = Path(path)
    if not path.is_file():
        raise GraspNetFormatError(path, "SDF file not found (make one with `gtg-data make-sdf`)")
    raw = path.read_bytes()
    head = raw.split(b"\n", 3)
    dims = _header_line(path, head, 0, 3, int, "three integer grid dims 'nx ny nz'")
    if min(dims) < 2:
        raise GraspNetFormatError(path, f"line 1: grid dims must be >= 2, got {dims}")
    origin = _header_line(path, head, 1, 3, float, "the grid origin 'ox oy oz'")
    (res,) = _header_line(path, head, 2, 1, float, "the cell size")
    if not (np.isfinite(res) and res > 0) or not np.all(np.isfinite(origin)):
        raise GraspNetFormatError(path, f"line 3: cell size must be a finite number > 0, got {res}")
    body = head[3] if len(head) > 3 else b""
    n = int(np.prod(dims))
    values = _parse_values(path, body, n)
    data = values.reshape(dims[2], dims[1], dims[0]).transpose(2, 1, 0)  # file: x fastest, z slowest
    return SdfGrid(data=np.ascontiguousarray(data), origin=np.array(origin), resolution=res, source=str(path))


_POW10 = np.array([10.0**k for k in range(23)])  # exact doubles 1e0 .. 1e22


@kernel
def _parse_decimal_lines(buf, n, pow10, out):
    """Parse one decimal number per line (sign, digits, '.', digits, optional exponent) into out (n,).

    Returns the count parsed, or -1 when a line is not a plain decimal or is outside the exact fast path
    (more than 2^53 in its digits, or a power of ten beyond 1e22): then the caller parses with pyarrow.
    On the fast path m / 10^k (or m * 10^k) of two exact doubles is one correctly rounded operation, so the
    result equals any correctly rounded parser's (pyarrow's, Python's float)."""
    i = 0
    L = buf.shape[0]
    count = 0
    while i < L:
        while i < L and (buf[i] == 32 or buf[i] == 9):  # spaces, tabs
            i += 1
        if i >= L:
            break
        if buf[i] == 10 or buf[i] == 13:  # blank line: only allowed at the end
            while i < L and (buf[i] == 10 or buf[i] == 13 or buf[i] == 32 or buf[i] == 9):
                i += 1
            if i < L:
                return -1
            break
        neg = False
        if buf[i] == 45 or buf[i] == 43:
            neg = buf[i] == 45
            i += 1
        m = 0
        frac = 0
        digits = 0
        big = False
        while i < L and 48 <= buf[i] <= 57:
            m = m * 10 + (buf[i] - 48)
            if m > 9007199254740992:
                big = True
                m = 0
            digits += 1
            i += 1
        if i < L and buf[i] == 46:
            i += 1
            while i < L and 48 <= buf[i] <= 57:
                m = m * 10 + (buf[i] - 48)
                if m > 9007199254740992:
                    big = True
                    m = 0
                frac += 1
                digits += 1
                i += 1
        if digits == 0 or big:
            return -1
        e = 0
        if i < L and (buf[i] == 101 or buf[i] == 69):
            i += 1
            eneg = False
            if i < L and (buf[i] == 45 or buf[i] == 43):
                eneg = buf[i] == 45
                i += 1
            ed = 0
            while i < L and 48 <= buf[i] <= 57:
                e = e * 10 + (buf[i] - 48)
                ed += 1
                i += 1
                if e > 1000:
                    return -1
            if ed == 0:
                return -1
            if eneg:
                e = -e
        while i < L and (buf[i] == 32 or buf[i] == 9 or buf[i] == 13):
            i += 1
        if i < L and buf[i] != 10:
            return -1
        i += 1  # the newline
        if count >= n:
            return -1
        k = frac - e
        v = float(m)
        if k > 22 or k < -22:
            if m != 0:
                return -1
        elif k >= 0:
            v = v / pow10[k]
        else:
            v = v * pow10[-k]
        out[count] = -v if neg else v
        count += 1
    return count


def _parse_values(path: Path, body: bytes, n: int) -> np.ndarray:
    """The n values after the header (one per line), float64; a bad or missing value names its line.

    A compiled exact parser takes the plain decimals SDFGen writes; anything else goes through pyarrow's CSV
    reader (both correctly rounded, so the values are the same either way)."""
    fast = np.empty(n, np.float64)
    if n > 0 and _parse_decimal_lines(np.frombuffer(body, np.uint8), n, _POW10, fast) == n:
        return fast
    return _parse_values_arrow(path, body, n)


def _parse_values_arrow(path: Path, body: bytes, n: int) -> np.ndarray:
    """_parse_values through pyarrow's CSV reader (and the error path naming the bad line)."""
    import pyarrow as pa
    import pyarrow.csv as pcsv

    try:
        table = pcsv.read_csv(
            io.BytesIO(body),
            read_options=pcsv.ReadOptions(column_names=["v"]),
            parse_options=pcsv.ParseOptions(delimiter="\x01"),
            convert_options=pcsv.ConvertOptions(column_types={"v": pa.float64()}),
        )
        vals = table.column(0).to_numpy(zero_copy_only=False)
        ok = len(vals) == n and np.all(np.isfinite(vals))
    except (pa.ArrowInvalid, ValueError):
        ok = False
    if ok:
        return vals.astype(np.float64, copy=False)
    # slow path, only to say where the file is wrong
    lines = body.split(b"\n")
    if lines and lines[-1].strip() == b"":
        lines = lines[:-1]
    for i, line in enumerate(lines[:n]):
        try:
            v = float(line)
        except ValueError:
            raise GraspNetFormatError(path, f"line {i + 4}: not a number: {line[:40]!r}") from None
        if not np.isfinite(v):
            raise GraspNetFormatError(path, f"line {i + 4}: value is not finite: {line[:40]!r}")
    if len(lines) < n:
        raise GraspNetFormatError(path, f"line {len(lines) + 4}: file ends after {len(lines)} of {n} values")
    raise GraspNetFormatError(path, f"line {n + 4}: {len(lines) - n} value(s) beyond the {n} the dims announce")


_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = int(os.environ.get("GTG_SDF_CACHE", "32"))  # grids kept per process (~8 MB each at dim 100)


def load_sdf(path: str | Path) -> SdfGrid:
    """read_sdf with a per-process LRU cache keyed by (path, size, mtime): each worker parses a file once."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise GraspNetFormatError(path, "SDF file not found (make one with `gtg-data make-sdf`)") from None
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    grid = read_sdf(path)
    _CACHE[key] = grid
    while len(_CACHE) > max(_CACHE_SIZE, 1):
        _CACHE.popitem(last=False)
    return grid


_FILE_HASHES: dict = {}


def sdf_file_hash(path: str | Path) -> str:
    """sha256 (16 hex digits) of a file's bytes, cached per process by (path, size, mtime)."""
    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _FILE_HASHES:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 22), b""):
                h.update(block)
        _FILE_HASHES[key] = h.hexdigest()[:16]
    return _FILE_HASHES[key]


def sdf_file_hashes(root: str | Path) -> dict[str, str | None]:
    """{"XXX": content hash of models/XXX/textured.sdf, or None where the model has none} for a root."""
    models = Path(root) / "models"
    if not models.is_dir():
        return {}
    out = {}
    for d in sorted(p for p in models.iterdir() if p.is_dir() and p.name.isdigit()):
        f = d / "textured.sdf"
        out[d.name] = sdf_file_hash(f) if f.is_file() else None
    return out


# ---------------------------------------------------------------------------------------------- writing


def format_values(values: np.ndarray, *, decimals: int = SDF_DECIMALS) -> bytes:
    """One fixed-point number per line ("-0.0123457\\n"), built as a byte array (no per-value Python)."""
    v = np.asarray(values, np.float64).reshape(-1)
    if not np.all(np.isfinite(v)):
        raise ValueError("SDF values must be finite")
    scale = 10**decimals
    q = np.rint(np.abs(v) * scale).astype(np.int64)
    neg = (v < 0) & (q > 0)
    ip, fp = np.divmod(q, scale)
    iw = max(1, len(str(int(ip.max(initial=0)))))
    width = 1 + iw + 1 + decimals + 1  # sign, integer digits, point, decimals, newline
    out = np.empty((len(v), width), np.uint8)
    out[:, 0] = np.where(neg, ord("-"), ord("0"))  # a leading zero where there is no sign: "00.0012345" parses
    for k in range(iw):  # per digit column, not per value
        out[:, iw - k] = ord("0") + (ip // 10**k) % 10
    out[:, iw + 1] = ord(".")
    for k in range(decimals):
        out[:, iw + 1 + decimals - k] = ord("0") + (fp // 10**k) % 10
    out[:, -1] = ord("\n")
    return out.tobytes()


def write_sdf(path: str | Path, grid: SdfGrid, *, decimals: int = SDF_DECIMALS) -> Path:
    """Write `grid` as SDFGen text (temporary file renamed into place); dex-net's SdfFile reads it."""
    path = Path(path)
    nx, ny, nz = grid.dims
    o = [repr(float(x)) for x in grid.origin]
    head = f"{nx} {ny} {nz}\n{o[0]} {o[1]} {o[2]}\n{float(grid.resolution)!r}\n"
    body = format_values(np.asarray(grid.data).transpose(2, 1, 0), decimals=decimals)  # x fastest
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(head.encode() + body)
    os.replace(tmp, path)
    return path


# ---------------------------------------------------------------------------------------------- building


def sdf_grid_frame(bounds: np.ndarray, *, dim: int = SDF_DIM, padding: int = SDF_PADDING) -> tuple[np.ndarray, float]:
    """(origin, cell size) of dex-net's SDFGen cube: res = largest extent / (dim - 2 padding), centred."""
    dim, padding = int(dim), max(int(padding), 1)
    if 2 * padding >= dim:
        raise ValueError(f"SDF padding {padding} leaves no cells inside a {dim}^3 grid")
    lo, hi = np.asarray(bounds, np.float64)
    ext = float(np.max(hi - lo))
    if not ext > 0:
        raise ValueError("mesh has zero extent")
    res = ext / (dim - 2 * padding)
    origin = 0.5 * (lo + hi) - 0.5 * dim * res
    return origin, res


def _triangle_samples(tri: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle (T,3,3) on a barycentric lattice whose covering radius is <= spacing."""
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    nsub = np.maximum(np.ceil(edge / spacing).astype(np.int64), 1)
    out = [tri.reshape(-1, 3)]
    for n in np.unique(nsub):  # one lattice per subdivision count, not per triangle
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        b = np.stack([i[keep], j[keep], n - i[keep] - j[keep]], axis=1) / n  # (P, 3) barycentric weights
        out.append(np.einsum("pk,tkd->tpd", b, tri[nsub == n]).reshape(-1, 3))
    return np.concatenate(out)


def surface_band(tri: np.ndarray, origin: np.ndarray, res: float, dims, band: float) -> np.ndarray:
    """Bool grid holding every cell nearer than `band` cells to the surface: the cells of dense triangle
    samples (covering radius res/2), grown by a Euclidean distance transform by band + 1.5 cells (the
    distance from a cell centre to its sample, plus the samples' spacing)."""
    from scipy import ndimage

    pts = _triangle_samples(tri, 0.5 * res)
    g = np.clip(np.rint((pts - origin) / res).astype(np.int64), 0, np.asarray(dims) - 1)
    shell = np.zeros(dims, bool)
    shell[g[:, 0], g[:, 1], g[:, 2]] = True
    return ndimage.distance_transform_edt(~shell) <= band + 1.5


def sdf_from_mesh(mesh, *, dim: int = SDF_DIM, padding: int = SDF_PADDING, exact_band: int = 3,
                  source: str = "<mesh>") -> SdfGrid:
    """SDFGen-layout signed distance grid of a closed triangle mesh (trimesh), with Open3D.

    Cells within `exact_band` cells of a triangle get Open3D's RaycastingScene.compute_signed_distance
    (closest point on the mesh; sign by ray parity, so the mesh must be closed). Farther cells, which no
    contact or normal computation reads (those stay within ~4 cells of the surface), get
    |value of the nearest band cell| + the distance to it, with the sign of their connected region.
    exact_band=None computes every cell exactly (slow: ~1e6 closest-point queries).
    """
    from scipy import ndimage

    o3d = load_open3d()

    V = np.asarray(mesh.vertices, np.float64)
    F = np.asarray(mesh.faces, np.int64)
    if len(V) == 0 or len(F) == 0:
        raise ValueError(f"{source}: mesh has no triangles")
    origin, res = sdf_grid_frame(np.stack([V.min(0), V.max(0)]), dim=dim, padding=padding)
    dims = (int(dim),) * 3
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(F.astype(np.uint32)))

    def signed(idx: np.ndarray) -> np.ndarray:
        pts = (origin + res * idx).astype(np.float32)
        return scene.compute_signed_distance(o3d.core.Tensor(pts)).numpy().astype(np.float64)

    if exact_band is None:
        idx = np.indices(dims).reshape(3, -1).T
        data = signed(idx).reshape(dims)
        return SdfGrid(data=data.astype(np.float64), origin=origin, resolution=res, source=source)
    band = surface_band(V[F], origin, res, dims, float(exact_band))
    data = np.zeros(dims, np.float64)
    bidx = np.argwhere(band)
    data[band] = signed(bidx)
    far = ~band
    if far.any():
        dist, nearest = ndimage.distance_transform_edt(far, return_indices=True)
        near_val = np.abs(data[nearest[0], nearest[1], nearest[2]])
        mag = near_val + res * dist
        labels, n = ndimage.label(far)  # each far region lies wholly inside or outside the surface
        reps = ndimage.minimum_position(np.arange(labels.size).reshape(dims), labels, np.arange(1, n + 1))
        region_sign = np.sign(signed(np.asarray(reps, np.int64).reshape(-1, 3)))
        region_sign[region_sign == 0] = 1.0
        data[far] = (region_sign[labels[far] - 1] * mag[far])
    return SdfGrid(data=data.astype(np.float64), origin=origin, resolution=res, source=source)


_MESH_CACHE: OrderedDict = OrderedDict()


def mesh_sdf(mesh, *, dim: int = SDF_DIM, padding: int = SDF_PADDING, exact_band: int = 3) -> SdfGrid:
    """sdf_from_mesh cached per process by the mesh's vertex/face content (for scenes built from meshes)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(np.asarray(mesh.vertices, np.float64)).tobytes())
    h.update(np.ascontiguousarray(np.asarray(mesh.faces, np.int64)).tobytes())
    key = (h.hexdigest(), int(dim), int(padding), exact_band)
    if key not in _MESH_CACHE:
        _MESH_CACHE[key] = sdf_from_mesh(mesh, dim=dim, padding=padding, exact_band=exact_band, source=f"<mesh {key[0][:12]}>")
        while len(_MESH_CACHE) > max(_CACHE_SIZE, 1):
            _MESH_CACHE.popitem(last=False)
    _MESH_CACHE.move_to_end(key)
    return _MESH_CACHE[key]

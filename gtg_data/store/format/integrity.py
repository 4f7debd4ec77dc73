"""File checksums of a unit (recorded in its manifest entry at commit) and the read-time checks against them.

Every file of a unit group (`zarr.json` documents and shard files) is recorded in the unit's manifest entry
as `files {path relative to units/<key>/: [size in bytes, crc32c hex]}` (optional in the 2.0 record:
absent in records migrated from 1.x). Readers check each
array's files the first time they touch the array: a listed file that is missing is damage, never fill
values; with `verify` on (the default) its size and crc32c must match too. `gtg_data.store.tools.verify` runs
the same checks over a whole store, plus the decoded content hashes and the CSR invariants.
"""

from __future__ import annotations

import os

from gtg_data.errors import StoreError
from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import unit_path

CHECKSUM = "crc32c"  # the algorithm of manifest `files` (hardware-accelerated; zarr's shard index uses it too)


def crc32c_hex(data) -> str:
    import google_crc32c

    return f"{google_crc32c.value(bytes(data)):08x}"


def unit_prefix(key: str) -> str:
    """units/<key>/: the prefix of every file of a unit (checksums are keyed by the path after it)."""
    return unit_path(key) + "/"


def list_unit_files(fs: StoreFS, key: str) -> list[str]:
    """Paths (relative to units/<key>/) of every file of a unit group, sorted; temporary files excluded."""
    base = fs.path(unit_prefix(key).rstrip("/"))
    out = []
    if fs.local:
        for dirpath, _dirs, files in os.walk(base):
            rel = os.path.relpath(dirpath, base)
            for f in files:
                if ".tmp" not in f:
                    out.append(f if rel == "." else f"{rel.replace(os.sep, '/')}/{f}")
    elif fs.fs.exists(base):
        for p in fs.fs.find(base):
            rel = p[len(base.rstrip("/")) + 1:] if p.startswith(base.rstrip("/")) else p
            out.append(rel.lstrip("/"))
    return sorted(out)


def unit_checksums(fs: StoreFS, key: str, *, skip_prefixes: tuple[str, ...] = ()) -> dict[str, list]:
    """`files` record of a unit as written: {relative path: [size, crc32c hex]} (files under skip_prefixes left out)."""
    out = {}
    for rel in list_unit_files(fs, key):
        if any(rel.startswith(p) for p in skip_prefixes):
            continue
        data = fs.read_bytes(unit_prefix(key) + rel)
        out[rel] = [len(data), crc32c_hex(data)]
    return out


def describe(key: str, array: str | None, rel: str | None) -> str:
    """`unit K, array A, file units/K/...` (the prefix of every store damage message)."""
    parts = [f"unit {key}"]
    if array:
        parts.append(f"array {array}")
    if rel:
        parts.append(f"file {unit_prefix(key)}{rel}")
    return ", ".join(parts)


def array_name(rel_array: str) -> str:
    """`graphs/node_xyz`, `candidates/score`, `labels/<hash>/score` -> a short array name for messages."""
    parts = rel_array.strip("/").split("/")
    if parts[0] == "labels" and len(parts) >= 3:
        return f"labels/{parts[2]}"
    return "/".join(parts[:2])


def check_file(fs: StoreFS, key: str, rel: str, *, expected, verify: bool = True, array: str | None = None) -> int:
    """Check one listed file (exists; with verify also size and crc32c); returns its size. StoreError on damage."""
    path = unit_prefix(key) + rel
    where = describe(key, array or array_name(rel.rsplit("/c/", 1)[0] if "/c/" in rel else os.path.dirname(rel)), rel)
    size, crc = int(expected[0]), str(expected[1])
    if not verify:
        if not fs.exists(path):
            raise StoreError(f"{where}: file is missing (store damaged; run `gtg-data verify`)")
        return size
    try:
        data = fs.read_bytes(path)
    except FileNotFoundError:
        raise StoreError(f"{where}: file is missing (store damaged; run `gtg-data verify`)") from None
    except OSError as exc:
        raise StoreError(f"{where}: unreadable: {exc}") from exc
    if len(data) != size:
        raise StoreError(f"{where}: {len(data)} bytes, the manifest records {size} (store damaged)")
    got = crc32c_hex(data)
    if got != crc:
        raise StoreError(f"{where}: {CHECKSUM} checksum {got} does not match the manifest's {crc} (store damaged)")
    return size


def array_files(files: dict, rel_array: str) -> dict[str, list]:
    """The listed files of one array (its zarr.json and shards), given its path relative to the unit group."""
    prefix = rel_array.strip("/") + "/"
    return {rel: v for rel, v in files.items() if rel.startswith(prefix)}


def file_checksum(data) -> list:
    """[size in bytes, crc32c hex] of a file's bytes (the form of every checksum the store records)."""
    return [len(data), crc32c_hex(data)]


def bytes_problem(data, expected) -> str | None:
    """Why `data` does not match a recorded [size, crc32c], or None."""
    size, crc = int(expected[0]), str(expected[1])
    if len(data) != size:
        return f"{len(data)} bytes, recorded {size} (store damaged)"
    got = crc32c_hex(data)
    if got != crc:
        return f"{CHECKSUM} checksum {got} does not match the recorded {crc} (store damaged)"
    return None


def check_bytes(data, expected, *, where: str, recorded_in: str) -> None:
    """StoreError naming `where` (a file) when data does not match its [size, crc32c] recorded in `recorded_in`."""
    if expected is None:
        return
    problem = bytes_problem(data, expected)
    if problem:
        raise StoreError(f"{where}: {problem.replace('recorded', f'{recorded_in} records')}; run `gtg-data verify`, "
                         "`gtg-data repair` rebuilds it")

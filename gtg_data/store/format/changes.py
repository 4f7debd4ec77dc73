"""changes/: the journal of units touched since the last finalize, so finalize and readers never list every unit.

Every unit write (commit, failure, relabel) first creates `changes/<key>@<nonce>` (an empty marker with a
unique name), then changes the unit. Finalize lists this one folder, folds the touched units' commit
records into manifest.parquet and deletes exactly the markers it listed; a marker created meanwhile has
another name and survives. A unit whose marker exists but which has no commit record (in flight, or its
writer crashed) keeps its marker until a later finalize finds it committed.
"""

from __future__ import annotations

import uuid

from gtg_data.store.format.fs import StoreFS
from gtg_data.store.format.layout import CHANGES_DIR


def mark_changed(fs: StoreFS, key: str) -> None:
    """Record that unit `key` is about to change (call before touching its manifest entry or data)."""
    fs.write_bytes(f"{CHANGES_DIR}/{key}@{uuid.uuid4().hex[:12]}", b"")


def list_changes(fs: StoreFS) -> dict[str, list[str]]:
    """{unit key: [marker names]} of every unit touched since the last finalize (one listing)."""
    out: dict[str, list[str]] = {}
    for name in fs.listdir(CHANGES_DIR):
        if "@" not in name or ".tmp-" in name:
            continue  # a temporary file of an interrupted local write
        out.setdefault(name.split("@", 1)[0], []).append(name)
    return out


def clear_changes(fs: StoreFS, names) -> None:
    """Delete the markers `names` (those a finalize has folded in)."""
    names = list(names)
    if not names:
        return
    if fs.local:
        for name in names:
            fs.delete(f"{CHANGES_DIR}/{name}")
    else:  # one bulk request where the file system supports it (S3 DeleteObjects takes 1000 keys)
        fs.fs.rm([fs.path(f"{CHANGES_DIR}/{name}") for name in names])

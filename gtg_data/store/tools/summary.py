"""The text summary of a store that `gtg-data info` prints (and the demo after building its store)."""

from __future__ import annotations

import logging

from gtg_data.cameras import CAMERAS
from gtg_data.errors import StoreError
from gtg_data.label_classes import CLASS_NAMES
from gtg_data.store.format.layout import STATS_FILE
from gtg_data.store.format.lock import STALE_AFTER_S, is_stale, read_lock

log = logging.getLogger(__name__)


def current_stats(store) -> tuple[dict, bool]:
    """stats.json if it matches the committed units, else statistics computed now (second value: from file).

    An absent stats.json (never finalized) or an outdated one (units committed since) is expected and
    recomputed from the commit records. A damaged one (checksum, JSON or shape) is recomputed too, with a
    warning naming the file (`gtg-data repair` rewrites it); any other error (an unreachable store, ...) raises."""
    if store.fs.exists(STATS_FILE):
        try:
            stats = _checked(store.stats())
        except (StoreError, ValueError) as exc:  # checksum, JSON or not a stats document
            log.warning("%s/%s is damaged (%s); statistics computed from the commit records instead", store.url,
                        STATS_FILE, exc)
        else:
            if stats["graphs"] == store.num_graphs and stats["units"]["committed"] == len(store.units):
                return stats, True
    return store.current_stats(), False  # summed from the units' partial stats: no unit data read


def _checked(stats) -> dict:
    """stats, if it holds what the summary reads; else a ValueError naming the missing part."""
    if not isinstance(stats, dict):
        raise ValueError(f"not a JSON object but {type(stats).__name__}")
    for key, kind in (("graphs", int), ("units", dict), ("class_counts", dict), ("nodes_per_graph", dict)):
        if not isinstance(stats.get(key), kind):
            raise ValueError(f"no {kind.__name__} {key!r}")
    if not isinstance(stats["units"].get("committed"), int):
        raise ValueError("no int 'units.committed'")
    return stats


def format_summary(store, stats: dict, from_file: bool, *, name: str | None = None, failed: int = 10,
                   du: bool = False) -> str:
    """Format, source, units, graphs per class and camera, nodes per graph, lock and up to `failed` failures.

    The size is the unit data recorded at each commit (no listing); du=True walks the store instead."""
    m = store.meta
    failed_keys = store.failed_units
    bad = [r for r in (store.record(k) for k in failed_keys[:max(failed, 0)]) if r is not None]  # a few reads
    size = store.size_bytes() if du else store.stored_bytes
    lines = [
        f"store        {name or store.url}",
        f"format       {m.format_version} (written by gtg-data {m.code_version}); created {m.created}, "
        f"updated {m.updated}",
        f"source       {m.source['root'] or '?'} ({m.source['kind']}); config hash {m.config_hash}",
        *_label_inputs_line(m.label_inputs),
        f"units        {len(store.units)} committed, {len(failed_keys)} failed",
        f"graphs       {store.num_graphs:,}; {'size on disk' if du else 'unit data'} {size / 2**20:,.1f} MiB"
        + ("" if from_file else "  (stats computed now: run finalize to refresh stats.json)"),
        f"{'class':<13}" + "".join(f"{c:>12}" for c in (*CAMERAS, "all")),
    ]
    for cls in CLASS_NAMES.values():
        row = [stats["class_counts"][c][cls] for c in (*CAMERAS, "all")]
        lines.append(f"{cls:<13}" + "".join(f"{v:>12,}" for v in row))
    npg = stats["nodes_per_graph"]
    lines.append(f"nodes/graph  mean {npg['mean']:.1f} (inside {npg['mean_inside']:.1f}, outside "
                 f"{npg['mean_outside']:.1f}), min {npg['min']}, max {npg['max']}, empty graphs {npg['empty_graphs']}")
    lock = read_lock(store.fs)
    if lock is None:
        lines.append("lock         none")
    else:
        stale, why = is_stale(lock, STALE_AFTER_S)
        lines.append(f"lock         {lock.describe()}" + (f"  STALE: {why}" if stale else ""))
    lines += [f"failed       {e['key']}: {e['error']}" for e in bad]
    if len(failed_keys) > len(bad):
        lines.append(f"failed       ... and {len(failed_keys) - len(bad)} more")
    return "\n".join(lines)


def _label_inputs_line(inputs: dict) -> list[str]:
    """`labels       contacts sdf on 12 textured.sdf files (3 models without one)`; nothing for a 2.0 store."""
    if not inputs:
        return []
    sdf = inputs.get("sdf")
    text = f"contacts {inputs.get('contacts', '?')}"
    if sdf is not None:
        missing = sum(v is None for v in sdf.values())
        text += f" on {len(sdf) - missing} textured.sdf files" + (f" ({missing} models without one)" if missing else "")
    return [f"labels       {text}"]

"""Ensemble training (paper, sub:m5): per member its own seed and scene fold, Adam + MSE on the score,
rebalanced streaming batches, the checkpoint with the lowest validation MSE kept, exact resume.

Under torchrun (WORLD_SIZE > 1) each member trains on every rank with DistributedDataParallel (train/ddp.py):
each rank streams its shard of the epoch, validation sums are added over the ranks, rank 0 alone writes."""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from gtg_data.config import config_hash, to_dict
from gtg_data.errors import GtgDataError
from gtg_data.files import write_json
from gtg_data.loader import GraphStream, RebalancedSampler
from gtg_data.loader.sampler import FewerGraphsWarning
from gtg_data.model import GtGNet, read_checkpoint, save_checkpoint
from gtg_data.model.checkpoint import CheckpointError, check_finite
from gtg_data.model.export import export_run
from gtg_data.progress import progress
from gtg_data.train import ddp, distributed
from gtg_data.train.config import TrainConfig
from gtg_data.train.folds import Fold, scene_folds
from gtg_data.train.metrics import plot_loss_curves, read_metrics_csv, write_metrics_csv

log = logging.getLogger(__name__)

# the run folder's ensemble.json and its reading live with the model, so inference does not import training
from gtg_data.model.run import (  # noqa: E402
    ENSEMBLE_FORMAT,
    ENSEMBLE_JSON,
    ENSEMBLE_VERSION,
    load_trained_ensemble,
    member_checkpoint,
    read_ensemble_json,
    resolve_device,
)


def store_hash(store) -> str:
    """Identity of a store's training data: units, their graph counts and label versions (16 hex digits)."""
    h = hashlib.sha256()
    for u in store.units:
        h.update(f"{u.key}|{u.num_graphs}|{getattr(u, 'label_hash', None)}\n".encode())
    if store.meta.config_hash:
        h.update(str(store.meta.config_hash).encode())
    if not store.units:
        h.update(np.ascontiguousarray(store.column("score")).tobytes())
    return h.hexdigest()[:16]


def _epoch_sums(model, batches, device, opt=None) -> tuple[float, int]:
    """One pass; trains when `opt` is given. Returns (sum of squared errors, graphs seen)."""
    sse, n = 0.0, 0
    model.train(opt is not None)
    with torch.set_grad_enabled(opt is not None):
        for b in batches:
            if opt is not None and len(b["y"]) < 2:
                continue  # BatchNorm cannot train on a single graph; the next epoch reorders anyway
            x, nbr, mask = b["x"].to(device, non_blocking=True), b["nbr"].to(device), b["mask"].to(device)
            y = b["y"].to(device)
            pred = model(x, nbr, mask)
            loss = torch.nn.functional.mse_loss(pred, y)
            if not torch.isfinite(loss):
                raise GtgDataError(
                    f"non-finite loss on a batch of graphs {b['ids'][:8].tolist()}...: check the store for "
                    "non-finite node coordinates or targets (`gtg-data info`); training stopped before the "
                    "weights were updated"
                )
            if opt is not None:
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            sse += float(loss.detach()) * len(y)
            n += len(y)
    return sse, n


def _mse(sse: float, n: int) -> tuple[float, int]:
    return (sse / n if n else math.nan), int(n)


def _run_epoch(model, batches, device, opt=None) -> tuple[float, int]:
    """One pass; trains when `opt` is given. Returns (MSE over graphs, graphs seen)."""
    return _mse(*_epoch_sums(model, batches, device, opt))


def _validate(model, stream, device, info) -> tuple[float, int]:
    """(MSE, graphs) of a validation stream; under DDP each rank scores its shard and the sums are added."""
    if not info.active:
        return _run_epoch(model, stream, device)
    sse, n = distributed.all_sum(info, _epoch_sums(model, stream, device), agree=True)
    return _mse(sse, int(n))


def _read_resume(last_path: Path, csv_path: Path, map_location):
    """(last.pt blob, metrics rows) of an earlier run, or (None, [])."""
    if not last_path.is_file():
        return None, []
    blob = read_checkpoint(last_path, map_location=map_location)
    action = "cannot resume from it (delete it to retrain this member from the start)"
    check_finite(last_path, blob.get("state_dict"), "weights", action=action)
    check_finite(last_path, blob.get("optimizer"), "optimizer state", action=action)
    return blob, read_metrics_csv(csv_path)


def validation_streams(store, *, loader_config, seed: int, val_scenes, rank: int | None = None,
                       world_size: int | None = None) -> dict[str, GraphStream]:
    """{"natural": every graph of the validation scenes, "rebalanced": a draw like the training set's}.

    Both are fixed (epoch 0 of their samplers), so every epoch is scored on the same graphs; with
    rank/world_size each stream delivers that rank's shard.
    """
    import dataclasses

    from gtg_data.label_classes import CLASS_COLLISION, CLASS_LOW_QUALITY

    reb = RebalancedSampler.from_store(store, config=loader_config, seed=seed, scenes=val_scenes, require_feasible=False)
    counts = reb.class_counts()  # natural: the rebalanced draw with every graph of each class taken
    nat_cfg = dataclasses.replace(loader_config, num_collision=counts[CLASS_COLLISION],
                                  num_low_quality=counts[CLASS_LOW_QUALITY])
    nat = RebalancedSampler.from_store(store, config=nat_cfg, seed=seed, scenes=val_scenes, require_feasible=False)
    out = {"natural": GraphStream(store, sampler=nat, config=loader_config, rank=rank, world_size=world_size),
           "rebalanced": GraphStream(store, sampler=reb, config=loader_config, rank=rank, world_size=world_size)}
    for s in out.values():
        s.set_epoch(0)
    return out


def _loader(stream: GraphStream, workers: int):
    if workers == 0:
        return stream
    return torch.utils.data.DataLoader(stream, batch_size=None, num_workers=workers, persistent_workers=False)


def train_member(store, out_dir: Path, fold: Fold, *, config: TrainConfig, resume: bool = False,
                 show_progress: bool = True) -> dict:
    """Train one member on its fold; returns its entry of ensemble.json. Files in out_dir/member_<i>/ (rank 0 writes).

    Progress: a bar per member on a terminal, else one line per epoch on stderr (epoch, train and validation
    MSE, best so far). A class with fewer graphs than an epoch set asks is not warned about here (every member,
    fold and validation draw would repeat it): `train_ensemble` warns once for the run.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FewerGraphsWarning)
        return _train_member(store, out_dir, fold, config, resume, show_progress)


def _train_member(store, out_dir: Path, fold: Fold, config: TrainConfig, resume: bool, show_progress: bool) -> dict:
    info = distributed.current()
    mdir = Path(out_dir) / f"member_{fold.index}"
    if info.main:
        mdir.mkdir(parents=True, exist_ok=True)
    last_path, best_path, csv_path = mdir / "last.pt", mdir / "best.pt", mdir / "metrics.csv"
    device = distributed.rank_device(info, config.device) if info.active else resolve_device(config.device)
    seed = config.seed + 1000 * fold.index
    torch.manual_seed(seed)
    model = GtGNet(config.model).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    # under DDP every stream delivers this rank's shard; the epoch sets are a function of the seed alone
    shard = {"rank": info.rank, "world_size": info.world_size} if info.active else {}
    train = GraphStream(store, config=config.loader, seed=seed, scenes=fold.train_scenes, **shard)
    vals = validation_streams(store, loader_config=config.loader, seed=seed, val_scenes=fold.val_scenes, **shard)
    start, best, best_epoch, rows = 0, math.inf, -1, []
    blob = None
    if resume:  # rank 0 reads, every rank loads the same state
        blob, rows = distributed.on_main(info, _read_resume, last_path, csv_path,
                                         "cpu" if info.active else device)
    if blob is not None:
        if blob.get("arch") != model.arch():
            raise CheckpointError(last_path, f"architecture {blob.get('arch')} differs from the configured {model.arch()}")
        model.load_state_dict(blob["state_dict"])
        opt.load_state_dict(blob["optimizer"])
        train.load_state_dict(blob["loader"])
        torch.set_rng_state(blob["torch_rng"])
        start, best, best_epoch = int(blob["epoch"]) + 1, float(blob["best_val_mse"]), int(blob["best_epoch"])
        rows = [r for r in rows if r["epoch"] < start]
        if int(blob.get("world_size", 1)) != info.world_size:
            log.warning("member %d: run was trained with %s processes, resumed with %d: each rank's share of "
                        "the data changes, so the weights will differ from an uninterrupted run", fold.index,
                        blob.get("world_size", 1), info.world_size)
        log.info("member %d: resuming at epoch %d (best val MSE %.5f at epoch %d)", fold.index, start, best, best_epoch)
    net = ddp.wrap(model, device) if info.active else model
    bar = progress(range(start, config.epochs), total=config.epochs, initial=start, desc=f"member {fold.index}",
                   disable=None if show_progress and info.main else True, unit="epoch", lines=True)
    for epoch in bar:
        t0 = time.perf_counter()
        train.set_epoch(epoch)
        if info.active:
            train_mse, n_train = _mse(*ddp.train_epoch(net, _loader(train, config.num_workers), device=device, opt=opt, info=info))
            t_train = time.perf_counter() - t0
            ddp.sync_buffers(model, info)  # identical BatchNorm running statistics before validation and saving
        else:
            train_mse, n_train = _run_epoch(model, _loader(train, config.num_workers), device, opt)
            t_train = time.perf_counter() - t0
        val = {name: _validate(model, s, device, info) for name, s in vals.items()}
        val_mse, n_val = val[config.select_on]
        improved = n_val > 0 and val_mse < best
        if improved:
            best, best_epoch = val_mse, epoch
            if info.main:
                save_checkpoint(best_path, model, epoch=epoch, val_mse=val_mse, seed=seed,
                                train_scenes=list(fold.train_scenes), val_scenes=list(fold.val_scenes))
        rows.append({"epoch": epoch, "train_mse": train_mse, "val_mse": val_mse, "best_val_mse": best,
                     "val_mse_natural": val["natural"][0], "val_mse_rebalanced": val["rebalanced"][0],
                     "train_graphs": n_train, "val_graphs": n_val, "val_graphs_natural": val["natural"][1],
                     "val_graphs_rebalanced": val["rebalanced"][1], "lr": config.lr,
                     "seconds": time.perf_counter() - t0, "train_seconds": t_train})
        if info.main:
            write_metrics_csv(csv_path, rows)
            save_checkpoint(last_path, model, optimizer=opt.state_dict(), loader=train.state_dict(), epoch=epoch,
                            best_val_mse=best, best_epoch=best_epoch, torch_rng=torch.get_rng_state(), seed=seed,
                            world_size=info.world_size)
            if (epoch + 1) % config.plot_every == 0 or epoch + 1 == config.epochs:
                plot_loss_curves(mdir / "loss_curve.png", {f"member {fold.index}": rows})
        bar.set_postfix({"train_mse": f"{train_mse:.4f}", "val_mse": f"{val_mse:.4f}",  # in this order
                         "best": f"{best:.4f}@{best_epoch + 1}" if best_epoch >= 0 else "none"})
    if info.main and not best_path.is_file():  # no validation graph at all: keep the last weights
        save_checkpoint(best_path, model, epoch=config.epochs - 1, val_mse=math.nan, seed=seed,
                        train_scenes=list(fold.train_scenes), val_scenes=list(fold.val_scenes))
    final = rows[-1] if rows else {}
    return {"index": fold.index, "seed": seed, "train_scenes": list(fold.train_scenes),
            "val_scenes": list(fold.val_scenes), "checkpoint": f"member_{fold.index}/best.pt",
            "best_epoch": best_epoch, "best_val_mse": None if math.isinf(best) else best,
            "final_train_mse": final.get("train_mse"), "epochs_done": len(rows),
            "num_parameters": model.num_parameters(), "metrics": f"member_{fold.index}/metrics.csv"}


def _check_out_dir(out: Path, resume: bool, ensemble_base: dict) -> None:
    mpath = out / ENSEMBLE_JSON
    existing = mpath.is_file() or any(out.glob("member_*/last.pt"))
    if existing and not resume:
        raise GtgDataError(f"{out} already holds a training run; pass --resume to continue it or choose another --out")
    if resume and mpath.is_file():
        old = json.loads(mpath.read_text())
        if old.get("store_hash") != ensemble_base["store_hash"]:
            raise GtgDataError(f"{mpath}: run was trained on store {old.get('store_hash')}, "
                               f"this store is {ensemble_base['store_hash']}")
        oc, nc = dict(old.get("config", {})), dict(ensemble_base["config"])
        oc.setdefault("select_on", "rebalanced")  # runs of gtg-data 0.1 selected on the rebalanced draw
        oc.pop("epochs", None), nc.pop("epochs", None)  # extending a run's epochs is allowed
        oc.pop("device", None), nc.pop("device", None)
        oc.pop("num_workers", None), nc.pop("num_workers", None)
        oc.pop("parallel", None), nc.pop("parallel", None)
        oc.pop("dist_backend", None), nc.pop("dist_backend", None)
        if oc != nc:
            diff = sorted(k for k in set(oc) | set(nc) if oc.get(k) != nc.get(k))
            raise GtgDataError(f"{mpath}: cannot resume with a different config (differs in {diff})")


_NOT_HASHED = ("epochs", "device", "num_workers", "parallel", "dist_backend")  # may change on --resume


def train_ensemble(store, out_dir, *, config: TrainConfig | None = None, resume: bool = False,
                   scenes=None, show_progress: bool = True) -> dict:
    """Train the ensemble on `store` (optionally only on `scenes`) into out_dir; returns the ensemble.json dict.

    Launched by torchrun (WORLD_SIZE > 1), or with a torch.distributed group already initialised, each member
    trains over all ranks with DistributedDataParallel, the members one after another; every rank returns
    the ensemble.json, rank 0 alone writes files.
    """
    config = config or TrainConfig()
    info, owned = distributed.init_from_env(backend=config.dist_backend, device=config.device)
    try:
        return _train_ensemble(store, Path(out_dir), config, resume, scenes, show_progress, info)
    finally:
        if owned:
            distributed.shutdown()


def _train_ensemble(store, out: Path, config: TrainConfig, resume: bool, scenes, show_progress: bool,
                    info: distributed.DistInfo) -> dict:
    if info.main:
        out.mkdir(parents=True, exist_ok=True)
    all_scenes = np.unique(store.column("scene")) if scenes is None else np.unique(np.asarray(list(scenes)))
    folds = scene_folds(all_scenes, config.ensemble, val_fraction=config.val_fraction, seed=config.seed)
    base = {"format": ENSEMBLE_FORMAT, "version": ENSEMBLE_VERSION, "config": to_dict(config),
            "config_hash": config_hash({k: v for k, v in to_dict(config).items() if k not in _NOT_HASHED}),
            "store": str(store.url), "store_hash": store_hash(store),
            "store_num_graphs": int(store.num_graphs), "architecture": GtGNet(config.model).arch(),
            # where the store's frames came from ({"root", "kind": real|synthetic}): predict reports it
            "store_source": dict(getattr(store.meta, "source", None) or {}) or None,
            "scenes": [int(s) for s in all_scenes],
            # the recipe the store was built with: inference rebuilds candidates and graphs the same way
            "pipeline_config": store.meta.pipeline_config or None}
    distributed.on_main(info, _check_out_dir, out, resume, base)
    if info.active and config.parallel > 1:
        raise GtgDataError(f"--parallel {config.parallel} cannot be combined with torchrun (WORLD_SIZE "
                           f"{info.world_size}): under torchrun the members train one after another, each on "
                           "every rank; launch separate jobs to train members at once")
    device = distributed.rank_device(info, config.device) if info.active else resolve_device(config.device)
    if info.main:
        warn_fewer_graphs(store, config, folds)
    members = []

    def record(entry):
        members.append(entry)
        members.sort(key=lambda m: m["index"])
        ensemble_json = {**base, "device": str(device), "world_size": info.world_size,
                    "dist_backend": info.backend or None, "members": list(members),
                    "num_parameters_total": int(sum(m["num_parameters"] for m in members)),
                    "complete": len(members) == len(folds)}
        if info.main:
            _write_json(out / ENSEMBLE_JSON, ensemble_json)
        return ensemble_json

    if config.parallel > 1 and len(folds) > 1:
        for entry in _train_members_parallel(store, out, folds, config, resume):
            ensemble_json = record(entry)
    else:
        for fold in folds:
            if info.main:
                log.info("member %d (%d of %d) on %s x %d: %d training scenes, validation scenes %s", fold.index,
                         fold.index + 1, len(folds), device, info.world_size, len(fold.train_scenes),
                         list(fold.val_scenes))
            ensemble_json = record(train_member(store, out, fold, config=config, resume=resume, show_progress=show_progress))
    if info.main:
        curves = {f"member {m['index']}": read_metrics_csv(out / m["metrics"]) for m in members}
        plot_loss_curves(out / "loss_curves.png", curves)
        export_run(out)  # scoring_weights.npz: CPU inference without torch (gtg_data.model.export)
    distributed.barrier(info)  # every rank returns once rank 0's files are complete
    return ensemble_json


def warn_fewer_graphs(store, config: TrainConfig, folds) -> dict[str, tuple[int, int]]:
    """Warn once for the whole run when members' training scenes hold fewer collision or low-quality graphs
    than an epoch set asks for (each such epoch set then takes all of them); returns {class: (fewest graphs
    of a member, graphs asked)} of the short classes. Validation draws are not checked: a held-out fold is
    small by design."""
    from gtg_data.label_classes import CLASS_COLLISION, CLASS_LOW_QUALITY

    scene, cls = np.asarray(store.column("scene")), np.asarray(store.column("cls"))
    scenes, idx = np.unique(scene, return_inverse=True)
    ok = (cls >= 0) & (cls < 3)
    per_scene = np.bincount(idx[ok] * 3 + cls[ok].astype(np.int64), minlength=3 * len(scenes)).reshape(-1, 3)
    short, flags = {}, {"collision": "--num-collision", "low-quality": "--num-low-quality"}
    for c, want, name in ((CLASS_COLLISION, config.loader.num_collision, "collision"),
                          (CLASS_LOW_QUALITY, config.loader.num_low_quality, "low-quality")):
        have = {f.index: int(per_scene[np.isin(scenes, list(f.train_scenes)), c].sum()) for f in folds}
        low = {i: n for i, n in have.items() if n < want}
        if low:
            short[name] = (min(low.values()), want)
            lo, hi = min(low.values()), max(low.values())
            log.warning("%s: the training scenes of member(s) %s hold only %s %s graphs (%s asked per epoch set, "
                        "%s); every epoch set takes all of them", store.url, ",".join(map(str, sorted(low))),
                        f"{lo:,}" if lo == hi else f"{lo:,}-{hi:,}", name, f"{want:,}", flags[name])
    return short


def _pin_worker(core_sets) -> None:
    """Initializer of a --parallel worker process: take one core set, pin to it, as many torch threads."""
    import os

    cores = core_sets.get()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, cores)
    torch.set_num_threads(max(1, len(cores)))


def _member_process(store_ref, out, fold, config, resume):
    """One member in a --parallel worker (a zarr store is reopened from its URL)."""
    if isinstance(store_ref, str):
        from gtg_data.store import open_store

        store_ref = open_store(store_ref)
    return train_member(store_ref, out, fold, config=config, resume=resume, show_progress=False)


def _train_members_parallel(store, out: Path, folds, config: TrainConfig, resume: bool):
    """Train the members in `config.parallel` processes at once (each member's own seed and fold, so each
    trains as it would alone); yields their ensemble.json entries as they finish."""
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n = min(config.parallel, len(folds))
    avail = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
    per = max(1, len(avail) // n)
    core_sets = [set(avail[(i * per) % len(avail):(i * per) % len(avail) + per]) for i in range(n)]
    from gtg_data.loader import InMemoryStore

    # a zarr store is reopened by URL in each process; an in-memory store travels whole
    ref = store if isinstance(store, InMemoryStore) else store.url
    log.info("training %d members in %d processes (cores %s)", len(folds), n, [sorted(c) for c in core_sets])
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()  # handed to each worker at its start (initargs): one core set per process
    for c in core_sets:
        queue.put(c)
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_pin_worker, initargs=(queue,)) as pool:
        futs = [pool.submit(_member_process, ref, out, f, config, resume) for f in folds]
        for fut in as_completed(futs):
            yield fut.result()


def _write_json(path: Path, obj: dict) -> None:
    write_json(path, obj, indent=2, default=str)


__all__ = ["train_ensemble", "train_member", "load_trained_ensemble", "member_checkpoint", "read_ensemble_json",
           "resolve_device", "store_hash", "warn_fewer_graphs"]

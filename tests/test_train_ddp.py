"""One member over 2 processes (DistributedDataParallel, gloo on CPU): identical weights on both ranks, the
epoch's graphs split between the ranks, rank 0 alone writing, exact resume, and the torchrun command line."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from gtg_data.errors import GtgDataError
from gtg_data.loader import GraphStream, LoaderConfig
from gtg_data.model import GtGNetConfig, read_checkpoint
from gtg_data.testing.distributed import run_ranks
from gtg_data.testing.graphs import random_store
from gtg_data.train import TrainConfig, scene_folds, train_ensemble

ROOT = Path(__file__).resolve().parents[1]


def _cfg(**kw):
    base = dict(epochs=3, ensemble=1, lr=0.01, device="cpu", plot_every=2,
                loader=LoaderConfig(num_collision=150, num_low_quality=150, batch_size=64, block_graphs=128,
                                    shuffle_buffer=256, resample_every=2),
                model=GtGNetConfig(hidden=16))
    base.update(kw)
    return TrainConfig(**base)


def _train_on_rank(store, jobs, probe_errors_in=None):
    """Rank worker: train_ensemble(store, out, cfg, resume) for each job in turn, with spies on the training
    batches and on every file write; then (optionally) two runs that must be refused on every rank."""
    import torch.distributed as dist

    from gtg_data.train import ddp, trainer

    results, cur = [], {}
    train_epoch = ddp.train_epoch

    def spy_epoch(net, batches, *, device, opt, info):
        cur["module"] = net.module
        got = cur["seen"].setdefault(int(batches.epoch), [])

        def record():
            for b in batches:
                got.append(b["ids"].numpy().copy())
                yield b
        return train_epoch(net, record(), device=device, opt=opt, info=info)

    def spy_write(name, fn):
        def wrapped(path, *a, **kw):
            cur["writes"].append((name, str(path)))
            return fn(path, *a, **kw)
        return wrapped

    ddp.train_epoch = spy_epoch
    for name in ("save_checkpoint", "write_metrics_csv", "plot_loss_curves", "_write_json"):
        setattr(trainer, name, spy_write(name, getattr(trainer, name)))
    for out, cfg, resume in jobs:
        cur.update(seen={}, writes=[])
        man = train_ensemble(store, out, config=cfg, resume=resume, show_progress=False)
        state = {k: v.detach().clone() for k, v in cur["module"].state_dict().items()}
        results.append({"rank": dist.get_rank(), "seen": cur["seen"], "writes": cur["writes"], "state": state,
                        "ensemble_json": man})
    errors = []
    if probe_errors_in is not None:  # refused on every rank, none left waiting in a collective
        out, cfg = probe_errors_in
        for o, c in ((out, cfg), (Path(out).parent / "par", _cfg(parallel=2))):
            try:
                train_ensemble(store, o, config=c, show_progress=False)
            except GtgDataError as exc:
                errors.append(str(exc))
    return results, errors


@pytest.fixture(scope="module")
def store():
    return random_store(1500, seed=21, n_scenes=5, frames_per_scene=2, feasible=0.25, min_nodes=20, max_nodes=60)


@pytest.fixture(scope="module")
def runs(store, tmp_path_factory):
    """One 2-rank job: an uninterrupted 3-epoch run, a 2-epoch run resumed to 3 epochs, two refused runs."""
    d = tmp_path_factory.mktemp("ddp")
    full, part = str(d / "full"), str(d / "part")
    jobs = [(full, _cfg(), False), (part, _cfg(epochs=2), False), (part, _cfg(), True)]
    (r0, e0), (r1, e1) = run_ranks(_train_on_rank, 2, store, jobs, (full, _cfg()))
    return d, list(zip(r0, r1)), (e0, e1)


def _single_process_sets(store, cfg, epochs):
    fold = scene_folds(np.unique(store.column("scene")), cfg.ensemble, val_fraction=cfg.val_fraction, seed=cfg.seed)[0]
    s = GraphStream(store, config=cfg.loader, seed=cfg.seed, scenes=fold.train_scenes, rank=0, world_size=1)
    return {e: np.sort(s.epoch_order(e)) for e in range(epochs)}


def test_two_ranks_identical_weights_split_epochs_rank0_writes(store, runs):
    d, results, errors = runs
    out, (r0, r1) = d / "full", results[0]
    assert [r0["rank"], r1["rank"]] == [0, 1]
    for k, v in r0["state"].items():
        assert torch.equal(v, r1["state"][k]), k
    last = read_checkpoint(out / "member_0" / "last.pt")
    assert last["world_size"] == 2 and last["epoch"] == 2
    for k, v in r0["state"].items():
        assert torch.equal(v, last["state_dict"][k]), k
    # every graph of the one-process epoch exactly once over the two ranks; the ranks' shards disjoint
    ref = _single_process_sets(store, _cfg(), 3)
    with open(out / "member_0" / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    for e, ids in ref.items():
        a, b = np.concatenate(r0["seen"][e]), np.concatenate(r1["seen"][e])
        assert len(a) and len(b)
        assert np.array_equal(np.sort(np.concatenate([a, b])), ids), e
        skipped = sum(len(x) for x in r0["seen"][e] + r1["seen"][e] if len(x) < 2)
        assert int(rows[e]["train_graphs"]) == len(ids) - skipped
    # the shards differ by whole blocks here, so the rank with fewer batches took zero-weight steps
    assert any(len(r0["seen"][e]) != len(r1["seen"][e]) for e in ref)
    assert r1["writes"] == []
    written = {Path(p).name for _, p in r0["writes"]}
    assert {"best.pt", "last.pt", "metrics.csv", "ensemble.json", "loss_curves.png"} <= written
    man = json.loads((out / "ensemble.json").read_text())
    assert man["world_size"] == 2 and man["dist_backend"] == "gloo" and man["complete"]
    assert r0["ensemble_json"]["members"] == r1["ensemble_json"]["members"]  # same best epoch and MSE on both ranks
    assert man["members"][0]["best_epoch"] == int(np.argmin([float(r["val_mse"]) for r in rows]))
    # both refusals reach both ranks: an existing run without --resume, and --parallel under torchrun
    for e in errors:
        assert len(e) == 2
        assert "--resume" in e[0] and "--parallel 2 cannot be combined" in e[1]


def test_two_ranks_resume_equals_uninterrupted(runs):
    d, results, _ = runs
    full, part = d / "full", d / "part"
    r0, r1 = results[2]
    assert sorted(r0["seen"]) == sorted(r1["seen"]) == [2]  # only the missing epoch was trained
    a = read_checkpoint(full / "member_0" / "last.pt")
    b = read_checkpoint(part / "member_0" / "last.pt")
    assert a["epoch"] == b["epoch"] == 2
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    for k, v in r1["state"].items():
        assert torch.equal(v, b["state_dict"][k]), k
    fa, fb = json.loads((full / "ensemble.json").read_text()), json.loads((part / "ensemble.json").read_text())
    assert [m["best_epoch"] for m in fa["members"]] == [m["best_epoch"] for m in fb["members"]]
    with open(part / "member_0" / "metrics.csv") as fh:
        assert [int(r["epoch"]) for r in csv.DictReader(fh)] == [0, 1, 2]


def test_torchrun_cli_two_members(tmp_path):
    from gtg_data.testing.graphs import write_random_store

    write_random_store(tmp_path / "s.zarr", units=3, per_unit=150, seed=3)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           "-m", "gtg_data.cli.main", "train", str(tmp_path / "s.zarr"), "--out", str(tmp_path / "run"),
           "--epochs", "1", "--ensemble", "2", "--hidden", "16", "--batch-size", "64", "--num-collision", "80",
           "--num-low-quality", "80", "--device", "cpu", "--dist-backend", "gloo", "--json"]
    res = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout)  # rank 0 alone prints the summary
    assert out["world_size"] == 2 and [m["member"] for m in out["members"]] == [0, 1]
    man = json.loads((tmp_path / "run" / "ensemble.json").read_text())
    assert man["complete"] and man["world_size"] == 2
    assert all((tmp_path / "run" / m["checkpoint"]).is_file() for m in man["members"])


def test_launch_environment_errors(monkeypatch):
    from gtg_data.train import distributed

    for v in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(v, raising=False)
    assert distributed.init_from_env() == (distributed.SINGLE, False)  # not under torchrun: one process
    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(GtgDataError, match="MASTER_ADDR"):
        distributed.init_from_env()
    monkeypatch.setenv("WORLD_SIZE", "two")
    with pytest.raises(GtgDataError, match="not an integer"):
        distributed.init_from_env()
    assert distributed.resolve_backend("auto", "cpu") == "gloo"
    with pytest.raises(GtgDataError, match="backend"):
        distributed.resolve_backend("mpi", "cpu")
    with pytest.raises(ValueError, match="dist_backend"):
        TrainConfig(dist_backend="mpi")

"""Scoring forms of an Ensemble and the choice between them, by measurement, once per machine.

An Ensemble can score graphs in three forms, all giving the same scores to float rounding:
* ``plain``: the Ensemble itself on dense batches (per member, BatchNorm as a layer; torch);
* ``fused``: FusedEnsemble on dense batches (BN folded, members stacked into batched matmuls; torch), the
  form that suits a GPU;
* ``flat``: FlatEnsemble on the real nodes only (BN folded, aligned widths, NumPy matmuls and compiled
  gather and pooling kernels, members one after another; no torch), the form that suits a CPU. It is built
  from an Ensemble or from a run's scoring export (gtg_data.model.export), so a CPU predictor never needs
  torch.
Which batch size (and, on a GPU, which form) is fastest depends on the device, the thread count and the
BLAS build, so the first scoring on a machine measures a few (form, batch size) pairs on synthetic graphs of
the paper's size and records the winner in a small JSON cache, ``$XDG_CACHE_HOME/gtg-data/scoring.json``
(``~/.cache/gtg-data/scoring.json``), keyed by device, threads, the library that does the matmuls (NumPy
and its BLAS on the CPU, torch on a GPU), member count and architecture. Later processes read the cache.
On the CPU only the flat form is tried (the torch forms never won there in bench_model, and trying them
would import torch); an explicit form (``--scoring``) still measures or uses it.
``GTG_DATA_SCORING=FORM[:BATCH]`` (e.g. ``flat:32``) skips the measurement; ``GTG_DATA_SCORING_CACHE``
names another cache file.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

FORMS = ("plain", "fused", "flat")
# (form, batch size) pairs tried at first use, per device type (kept few: the first use pays for them; the
# plain form never won on a CPU in bench_model, so it is not tried there)
TRIALS = {"cpu": (("flat", 16), ("flat", 32), ("flat", 64)),
          "cuda": (("fused", 1024), ("fused", 4096), ("plain", 1024))}
DEFAULT_BATCH = {"flat": 32, "fused": 1024, "plain": 1024}  # when a form is forced without a batch size
PROBE_GRAPHS = 256  # synthetic graphs scored per trial (nodes 100-140, as the paper's 70 + 70 graphs)
_MEMO: dict[str, ScoringPlan] = {}


@dataclass(frozen=True, kw_only=True)
class ScoringPlan:
    """How to score: the form and the graphs per batch."""

    form: str
    batch_size: int

    def __post_init__(self):
        if self.form not in FORMS:
            raise ValueError(f"scoring form {self.form!r} is not one of {FORMS}")
        if self.batch_size < 1:
            raise ValueError(f"scoring batch size must be >= 1, got {self.batch_size}")


def cache_file() -> Path:
    """The scoring-plan cache: GTG_DATA_SCORING_CACHE, else $XDG_CACHE_HOME/gtg-data/scoring.json."""
    if os.environ.get("GTG_DATA_SCORING_CACHE"):
        return Path(os.environ["GTG_DATA_SCORING_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "gtg-data" / "scoring.json"


def _device_type(device) -> str:
    return str(device).split(":")[0]


def members_and_arch(ensemble) -> tuple[int, dict]:
    """(member count, architecture dict) of an Ensemble, a FlatEnsemble or ScoringWeights."""
    if hasattr(ensemble, "models"):
        return len(ensemble.models), ensemble.models[0].arch()
    if hasattr(ensemble, "num_members"):
        return ensemble.num_members, ensemble.arch
    return len(ensemble.members), ensemble.arch


def blas_name() -> str:
    """NumPy's version and BLAS (name and version), as its build configuration records them."""
    try:
        blas = np.__config__.CONFIG["Build Dependencies"]["blas"]
        return f"numpy {np.__version__} {blas.get('name')} {blas.get('version')}"
    except (AttributeError, KeyError, TypeError):
        return f"numpy {np.__version__}"


def plan_key(ensemble, device) -> str:
    """What the best plan depends on: device, threads, the matmul library (NumPy + BLAS on the CPU, torch on a
    GPU), members, architecture. On the CPU the key needs no torch."""
    members, arch = members_and_arch(ensemble)
    arch = json.dumps(arch, sort_keys=True)
    if _device_type(device) == "cpu":
        from gtg_data.threads import get_threads

        return f"cpu|threads {get_threads()}|{blas_name()}|members {members}|{arch}"
    import torch

    device = torch.device(device)
    name = torch.cuda.get_device_name(device)
    return (f"{device.type}:{name}|threads {torch.get_num_threads()}|torch {torch.__version__}|"
            f"members {members}|{arch}")


def plan_from_env() -> ScoringPlan | None:
    """The plan GTG_DATA_SCORING forces ("FORM" or "FORM:BATCH"), if set."""
    value = os.environ.get("GTG_DATA_SCORING", "").strip()
    if not value:
        return None
    form, _, batch = value.partition(":")
    try:
        return ScoringPlan(form=form, batch_size=int(batch) if batch else DEFAULT_BATCH.get(form, 64))
    except ValueError as exc:
        raise ValueError(f"GTG_DATA_SCORING={value!r}: {exc} (expected FORM[:BATCH], FORM one of {FORMS})") from None


def _read_cache(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}  # absent or damaged: measured again and rewritten


def choose_plan(ensemble, device, *, form: str = "auto", batch_size: int | None = None) -> ScoringPlan:
    """The scoring plan for this ensemble on this device: given values win, else GTG_DATA_SCORING, else the
    cache, else a measurement (recorded in the cache). A form given without a batch size measures only it."""
    if form != "auto" and batch_size:
        return ScoringPlan(form=form, batch_size=int(batch_size))
    forced = plan_from_env()
    if forced is not None and form in ("auto", forced.form):
        return ScoringPlan(form=forced.form, batch_size=int(batch_size or forced.batch_size))
    kind = _device_type(device)
    if kind == "cpu" and not hasattr(ensemble, "models") and form not in ("auto", "flat"):
        raise ValueError(f"scoring form {form!r} needs the torch Ensemble; these weights score in the flat form only")
    key = plan_key(ensemble, device) + (f"|form {form}" if form != "auto" else "")
    if kind == "cpu" and form in ("fused", "plain"):
        import torch

        key += f"|torch {torch.__version__} threads {torch.get_num_threads()}"
    plan = _MEMO.get(key)
    path = cache_file()
    if plan is None:
        entry = _read_cache(path).get(key)
        try:
            plan = ScoringPlan(form=entry["form"], batch_size=int(entry["batch_size"])) if isinstance(entry, dict) else None
        except (KeyError, TypeError, ValueError):
            plan = None
    if plan is None:
        trials = [t for t in TRIALS.get(kind, TRIALS.get("cuda", ())) if form in ("auto", t[0])]
        if not trials:
            trials = [(form, DEFAULT_BATCH.get(form, 64))]
        log.info("measuring the fastest scoring form on %s (once; recorded in %s)", device, path)
        plan, table = measure(ensemble, device, trials)
        _write_entry(path, key, {"form": plan.form, "batch_size": plan.batch_size,
                                 "graphs_per_s": {f"{f}:{b}": round(v, 1) for (f, b), v in table.items()}})
    _MEMO[key] = plan
    if batch_size:
        plan = ScoringPlan(form=plan.form, batch_size=int(batch_size))
    return plan


def _write_entry(path: Path, key: str, entry: dict) -> None:
    from gtg_data.files import write_json

    data = _read_cache(path)
    data[key] = entry
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, data)
    except OSError as exc:  # a read-only home: measured again next process, never an error
        log.info("scoring plan not cached (%s: %s)", path, exc)


def probe_graphs(n: int = PROBE_GRAPHS, *, seed: int = 0, k: int = 5):
    """Synthetic CSR graphs of the paper's size (100-140 nodes, local kNN-like neighbours) for timing."""
    from gtg_data.graphs.csr import CSRGraphs

    rng = np.random.default_rng(seed)
    counts = rng.integers(100, 141, n)
    ptr = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=ptr[1:])
    m = int(ptr[-1])
    local = np.arange(m) - np.repeat(ptr[:-1], counts)
    size = np.repeat(counts, counts)
    nbr = (local[:, None] + rng.integers(0, 139, (m, k))) % size[:, None]
    region = (local >= np.repeat(counts // 2, counts)).astype(np.uint8)
    return CSRGraphs(node_xyz=rng.normal(0, 0.03, (m, 3)).astype(np.float32), node_region=region, nbr=nbr.astype(np.uint8), node_ptr=ptr)


def measure(ensemble, device, trials) -> tuple[ScoringPlan, dict]:
    """Best (form, batch) of `trials` by graphs/s on probe graphs (one timed run after a one-batch warm-up)."""
    csr = probe_graphs()
    table = {}
    for form, bs in trials:
        scorer = GraphScorer(ensemble, device=device, plan=ScoringPlan(form=form, batch_size=bs))
        scorer.score(csr.slice(0, bs))  # warm-up: kernels loaded, caches and allocator primed
        t0 = time.perf_counter()
        scorer.score(csr)
        table[(form, bs)] = len(csr) / (time.perf_counter() - t0)
    form, bs = max(table, key=table.get)
    return ScoringPlan(form=form, batch_size=bs), table


class GraphScorer:
    """An ensemble prepared in one form on one device: score(csr) -> (N,) float32 ensemble-mean scores.

    `ensemble`: a (torch) Ensemble, any form; or, torch-free on the CPU, the flat form's weights (ScoringWeights
    of a run's scoring export, or a FlatEnsemble). Build it once per loaded ensemble (Predictor does); the
    weights are copied into the form, so later changes to the Ensemble are not seen. A non-finite score is a
    GtgDataError, never NaN rows."""

    def __init__(self, ensemble, *, device=None, plan: ScoringPlan | None = None, form: str = "auto",
                 batch_size: int | None = None):
        from gtg_data.model.export import ScoringWeights
        from gtg_data.model.flat import FlatEnsemble

        if isinstance(ensemble, (ScoringWeights, FlatEnsemble)):
            if device is not None and _device_type(device) != "cpu":
                raise ValueError(f"the flat form's weights score on the CPU only, not on {device}")
            self.device = "cpu"
            flat = ensemble if isinstance(ensemble, FlatEnsemble) else FlatEnsemble(ensemble)
            if plan is None:
                plan = choose_plan(flat, "cpu", form=form, batch_size=batch_size)
            if plan.form != "flat":
                raise ValueError(f"scoring form {plan.form!r} needs the torch Ensemble, not the flat form's weights")
            self.plan, self.ensemble, self.form, self.num_members = plan, None, flat, flat.num_members
            return
        from gtg_data.model.ensemble import Ensemble

        if not isinstance(ensemble, Ensemble):
            raise TypeError(f"GraphScorer needs an Ensemble or ScoringWeights, got {type(ensemble).__name__}")
        import torch

        self.device = torch.device(device) if device is not None else next(ensemble.parameters()).device
        if plan is None:
            plan = choose_plan(ensemble, self.device, form=form, batch_size=batch_size)
        if plan.form == "flat" and self.device.type != "cpu":
            plan = ScoringPlan(form="fused", batch_size=plan.batch_size)  # the compiled kernels run on the CPU only
        self.plan = plan
        self.ensemble = ensemble.eval()
        self.num_members = len(ensemble.models)
        if plan.form == "fused":
            from gtg_data.model.fused import FusedEnsemble

            self.form = FusedEnsemble(ensemble).to(self.device)
        elif plan.form == "flat":
            self.form = FlatEnsemble(ensemble)
        else:
            self.form = ensemble.to(self.device)

    def score(self, csr, *, inside_only: bool = False, max_nodes: int = 140, k: int | None = None) -> np.ndarray:
        """Ensemble mean of every graph of `csr`, float32 (N,), densified as in training."""
        n = len(csr.node_ptr) - 1
        if n == 0:
            return np.zeros(0, np.float32)
        k = np.asarray(csr.nbr).shape[1] if k is None else k
        bs = self.plan.batch_size
        if self.plan.form == "flat":
            from gtg_data.model.flat import flat_batch

            starts = range(0, n, bs)
            threads = min(self._threads(), len(starts))

            def one(a: int, form=self.form) -> np.ndarray:
                return form(flat_batch(csr.slice(a, a + bs), max_nodes=max_nodes, inside_only=inside_only, k=k))

            from gtg_data.threads import blas_threads_limited

            with blas_threads_limited(1):  # every batch on one core: the scores do not depend on the threads
                if threads <= 1:
                    scores = np.concatenate([one(a) for a in starts])
                else:
                    scores = np.concatenate(self._spread(one, starts, threads))
            self._check(scores)
            return scores.astype(np.float32, copy=False)
        import torch

        from gtg_data.graphs.csr import densify

        batches = ({key: torch.from_numpy(np.ascontiguousarray(v)) for key, v in
                    densify(csr.slice(a, a + bs), max_nodes=max_nodes, inside_only=inside_only, k=k).items()}
                   for a in range(0, n, bs))
        scores = self.form.score_batches(batches, device=self.device)  # both forms check for non-finite scores
        return scores.numpy().astype(np.float32)

    def _threads(self) -> int:
        from gtg_data.threads import get_threads

        return get_threads()

    def _spread(self, one, starts, threads: int) -> list:
        """one(a) of every batch start, whole batches spread over `threads` threads (each with its own buffers;
        the caller holds the BLAS to one thread; the kernels and matmuls release the GIL)."""
        import threading
        from concurrent.futures import ThreadPoolExecutor

        if getattr(self, "_pool", None) is None or self._pool_size != threads:
            if getattr(self, "_pool", None) is not None:
                self._pool.shutdown(wait=False)  # the thread count changed: the old pool's threads end
            self._pool = ThreadPoolExecutor(threads, thread_name_prefix="gtg-score")
            self._pool_size, self._local = threads, threading.local()

        def task(a):
            form = getattr(self._local, "form", None)
            if form is None:
                form = self._local.form = self.form.for_thread()
            return one(a, form)

        return list(self._pool.map(task, starts))

    def _check(self, scores: np.ndarray) -> None:
        bad = ~np.isfinite(scores)
        if bad.any():
            from gtg_data.errors import GtgDataError

            raise GtgDataError(f"the ensemble gave {int(bad.sum())} non-finite score(s); "
                               "its weights or the input are broken, no scores are written")

    def describe(self) -> dict:
        return {"form": self.plan.form, "batch_size": self.plan.batch_size, "device": str(self.device),
                "members": self.num_members}

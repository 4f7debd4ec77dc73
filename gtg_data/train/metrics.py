"""Per-epoch training metrics: CSV rows and the loss-curve PNG."""

from __future__ import annotations

import csv
from pathlib import Path

from gtg_data.files import atomic_path

# val_mse is the MSE the best epoch is selected on (TrainConfig.select_on); both validation MSEs are logged;
# seconds: the whole epoch, train_seconds: its training pass only (graphs/s = train_graphs / train_seconds)
FIELDS = ("epoch", "train_mse", "val_mse", "best_val_mse", "val_mse_natural", "val_mse_rebalanced", "train_graphs",
          "val_graphs", "val_graphs_natural", "val_graphs_rebalanced", "lr", "seconds", "train_seconds")
_INT_FIELDS = ("epoch", "train_graphs", "val_graphs", "val_graphs_natural", "val_graphs_rebalanced")


def write_metrics_csv(path: Path, rows: list[dict]) -> None:
    """Rewrite the metrics CSV (one row per finished epoch)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})


def read_metrics_csv(path: Path) -> list[dict]:
    """Rows of a metrics CSV as dicts of numbers (empty when absent)."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return [{k: (int(v) if k in _INT_FIELDS else float(v)) for k, v in r.items() if v not in ("", None)}
                for r in csv.DictReader(fh)]


def loss_curves_title(curves: dict[str, list[dict]]) -> str:
    """"GtG 2.0 training: member 0" for one member's curves, "GtG 2.0 ensemble training (3 members)" else."""
    if len(curves) == 1:
        return f"GtG 2.0 training: {next(iter(curves))}"
    return f"GtG 2.0 ensemble training ({len(curves)} members)"


def plot_loss_curves(path: Path, curves: dict[str, list[dict]], *, title: str | None = None) -> None:
    """PNG of train/validation MSE per epoch for each member (log scale); a star marks each member's best
    validation epoch (the checkpoint it keeps). Epoch ticks are whole epochs; the title names the member
    when there is one (loss_curves_title), else says how many."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(9, 4.5), dpi=110)
    for i, (name, rows) in enumerate(curves.items()):
        if not rows:
            continue
        ep = [r["epoch"] for r in rows]
        color = f"C{i % 10}"
        ax.plot(ep, [r["train_mse"] for r in rows], color=color, lw=1.0, alpha=0.6, label=f"{name} train")
        val = [r["val_mse"] for r in rows]
        ax.plot(ep, val, color=color, lw=1.6, ls="--", label=f"{name} val")
        finite = [(v, e) for v, e in zip(val, ep) if v == v]  # NaN-free
        if finite:  # the checkpoint kept: the best validation epoch
            v, e = min(finite)
            ax.plot([e], [v], marker="*", ms=11, color=color, mec="black", mew=0.6, ls="none",
                    label=f"{name} best: epoch {e}, val {v:.4g}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)  # beside the curves
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # whole epochs, also for a 2-epoch run
    epochs = [r["epoch"] for rows in curves.values() for r in rows]
    if epochs and max(epochs) == min(epochs):
        ax.set_xlim(min(epochs) - 0.5, max(epochs) + 0.5)
    ax.set_title(title or loss_curves_title(curves))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

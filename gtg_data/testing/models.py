"""Small untrained GtGNet members for tests (torch needed)."""

from __future__ import annotations


def calibrated_members(members: int = 3, *, seed: int = 0, **config) -> list:
    """`members` GtGNets (eval mode) whose BatchNorm layers hold non-trivial running statistics.

    Each member runs one training-mode pass over a seeded random batch, so folding BatchNorm into the
    Linear before it (the scoring forms) is exercised with real means and variances, not the identity.
    `config` goes to GtGNetConfig.
    """
    import torch

    from gtg_data.graphs.csr import densify
    from gtg_data.model import GtGNet, GtGNetConfig
    from gtg_data.testing.graphs import random_csr

    torch.manual_seed(seed)
    models = [GtGNet(GtGNetConfig(**config)) for _ in range(members)]
    batch = densify(random_csr(24, seed=9, min_nodes=20, max_nodes=60), max_nodes=140)
    b = {k: torch.from_numpy(v) for k, v in batch.items()}
    for m in models:
        with torch.no_grad():
            m.train()(b["x"], b["nbr"], b["mask"])
    return [m.eval() for m in models]

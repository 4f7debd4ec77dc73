"""The sampler's pools held as class counts per bucket draw exactly the sets of explicit id pools."""

from __future__ import annotations

import numpy as np
import pytest

from gtg_data.loader import LoaderConfig, RebalancedSampler


def reference_set(cls, eligible, seed, rnd, want_collision, want_low):
    """The epoch set drawn from explicit pools (np.flatnonzero per class), as the sampler did before."""
    rng = np.random.default_rng([seed, 0x5E7, rnd])
    parts = [np.flatnonzero(eligible & (cls == 2))]
    for c, want in ((0, want_collision), (1, want_low)):
        pool = np.flatnonzero(eligible & (cls == c))
        parts.append(pool if len(pool) <= want else rng.choice(pool, size=want, replace=False))
    return np.sort(np.concatenate(parts))


@pytest.mark.parametrize("scenes", [None, [1, 4]])
def test_bucketed_pools_equal_explicit_pools(monkeypatch, scenes):
    monkeypatch.setattr(RebalancedSampler, "POOL_BUCKET", 997)  # many buckets, ragged last one
    rng = np.random.default_rng(0)
    cls = rng.choice([0, 1, 2], 20_000, p=[0.5, 0.3, 0.2]).astype(np.int8)
    scene = np.repeat(np.arange(5), 4000)
    cfg = LoaderConfig(num_collision=3000, num_low_quality=1500, resample_every=2)
    s = RebalancedSampler(cls, np.array([0]), np.array([len(cls)]), config=cfg, seed=7, scene=scene, scenes=scenes)
    eligible = np.ones(len(cls), bool) if scenes is None else np.isin(scene, scenes)
    assert s.class_counts() == {c: int((eligible & (cls == c)).sum()) for c in (2, 0, 1)}
    for epoch in (0, 2, 5):
        np.testing.assert_array_equal(s.epoch_set(epoch), reference_set(cls, eligible, 7, epoch // 2, 3000, 1500))

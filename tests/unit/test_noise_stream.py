"""The Monte Carlo's lazily drawn noise blocks are exactly the samples' own streams (design note §4:
sample i draws from SeedSequence(root) spawn i, whatever the batch or the block size)."""
from __future__ import annotations

import numpy as np
import pytest

from symascent.config.scenario import load
from symascent.montecarlo.sampling import NoiseStream, draw


@pytest.mark.parametrize("case", ["baseline", "baseline_aided"])
def test_noise_stream_rows_equal_each_samples_draw_across_blocks(case):
    sc = load(case)
    idx = [3, 0, 11]
    ns = NoiseStream(sc, 7, idx, block=5)                 # small blocks: several block boundaries
    n = 13
    want = [draw(sc, 7, i, ns.K).noise[:n] for i in idx]
    got = np.array([ns(k).copy() for k in range(n)])      # (n, B, nw)
    for b in range(len(idx)):
        assert np.array_equal(got[:, b], want[b])
    assert np.array_equal(ns.sources, np.array([draw(sc, 7, i, 1).sources for i in idx]))
    with pytest.raises(ValueError, match="before the current block"):
        ns(2)

"""Compiled loops of the round-cache build (numba, gtg_data.jit), each with the NumPy reference it must equal.

- :func:`gather_into_kernel` -- :func:`gather_into_reference` (``CSRGraphs.take``'s node rows): the selected
  graphs of one decoded store block copied straight into their place in the cache's preallocated arrays,
  so the build's readers fill the cache in any order, in parallel, without an intermediate copy.

Serial kernels with the GIL released: the build runs one per reader thread.
"""

from __future__ import annotations

import numpy as np

from gtg_data.jit import kernel


@kernel
def gather_into_kernel(xyz, region, nbr, ptr, sel, out_xyz, out_region, out_nbr):
    """Node rows of the graphs sel (in that order) of CSR arrays (xyz (M, 3), region (M,), nbr (M, k), ptr
    (N+1,)) written to out_xyz, out_region, out_nbr from their row 0 on; returns the rows written."""
    k = nbr.shape[1]
    o = 0
    for i in range(sel.shape[0]):
        for r in range(ptr[sel[i]], ptr[sel[i] + 1]):
            out_xyz[o, 0] = xyz[r, 0]
            out_xyz[o, 1] = xyz[r, 1]
            out_xyz[o, 2] = xyz[r, 2]
            out_region[o] = region[r]
            for j in range(k):
                out_nbr[o, j] = nbr[r, j]
            o += 1
    return o


def gather_into_reference(xyz, region, nbr, ptr, sel, out_xyz, out_region, out_nbr) -> int:
    """gather_into_kernel in NumPy: one row gather per array (the reference the tests compare against)."""
    sel = np.asarray(sel, np.int64)
    counts = ptr[sel + 1] - ptr[sel]
    rows = np.repeat(ptr[sel], counts) + (np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts))
    n = len(rows)
    out_xyz[:n] = xyz[rows]
    out_region[:n] = region[rows]
    out_nbr[:n] = nbr[rows]
    return n

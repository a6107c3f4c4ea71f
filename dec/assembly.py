"""Sparse assembly helpers: chunked per-face loops and a preallocated COO buffer.

Per-face work is done in chunks of CHUNK faces so that temporaries stay a few MB: large fresh
allocations cost a page fault per 4 KiB on first touch (measured here: 0.23 s for a 96 MB array,
against 0.013 s to rewrite it), and small ones are recycled by the allocator.
"""
import numpy as np
import scipy.sparse as sp

CHUNK = 1 << 15


def chunks(n, size=CHUNK):
    """Slices covering range(n) in steps of ``size``."""
    for start in range(0, n, size):
        yield slice(start, min(start + size, n))


class COOBuffer:
    """Preallocated (rows, cols, vals) for ``total`` entries, filled block by block, then summed to CSR."""

    def __init__(self, total, shape):
        self.rows = np.empty(total, dtype=np.int32)
        self.cols = np.empty(total, dtype=np.int32)
        self.vals = np.empty(total, dtype=np.float64)
        self.shape, self.cursor = shape, 0

    def add(self, rows, cols, vals):
        """Append a block; ``rows``/``cols`` broadcast against ``vals``."""
        vals = np.asarray(vals)
        k = vals.size
        s = slice(self.cursor, self.cursor + k)
        self.rows[s].reshape(vals.shape)[...] = rows
        self.cols[s].reshape(vals.shape)[...] = cols
        self.vals[s] = vals.ravel()
        self.cursor += k

    def tocsr(self):
        """The CSR matrix of the entries added so far (duplicates summed)."""
        n = self.cursor
        return sp.csr_matrix((self.vals[:n], (self.rows[:n], self.cols[:n])), shape=self.shape)

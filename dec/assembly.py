"""Sparse assembly helpers: chunked per-face loops, a preallocated COO buffer, and TwinStencil
(rows that join each face side to its twin, written straight into CSR).

Per-face work is done in chunks of CHUNK faces so that temporaries stay a few MB: large fresh
allocations cost a page fault per 4 KiB on first touch (measured here: 0.23 s for a 96 MB array,
against 0.013 s to rewrite it), and small ones are recycled by the allocator.
"""
import numpy as np
import scipy.sparse as sp

from . import parallel

CHUNK = 1 << 15


def chunks(n, size=None):
    """Slices covering range(n) in steps of ``size`` (default CHUNK)."""
    size = size or CHUNK
    for start in range(0, n, size):
        yield slice(start, min(start + size, n))


def for_chunks(n, body, size=None):
    """``body(sl)`` for every slice of :func:`chunks`, on dec.parallel's threads: the bodies must
    write disjoint outputs and read nothing that another computes."""
    parallel.run_all(*(lambda sl=sl: body(sl) for sl in chunks(n, size)))


#: Rows per block of scale_rows (its temporary: the row index of every entry in the block).
ROW_BLOCK = 1 << 16


def scale_rows(A, s):
    """A := diag(s) A, in place, for a CSR matrix A: block by block of rows, so that the temporary
    repeat of s is a block's size, not A's (168 MB of fresh memory at 1M vertices for pv_stable)."""
    indptr = A.indptr
    for sl in chunks(A.shape[0], ROW_BLOCK):
        lo, hi = indptr[sl.start], indptr[sl.stop]
        A.data[lo:hi] *= np.repeat(s[sl], np.diff(indptr[sl.start:sl.stop + 1]))
    return A


def row_blocks(A, n):
    """A CSR matrix cut into at most n blocks of consecutive rows with about equal stored entries:
    [(rows slice, block)], the blocks zero-copy views of A's data and indices."""
    cuts = np.searchsorted(A.indptr, np.linspace(0, A.nnz, n + 1)[1:-1])
    bounds = [0, *sorted(set(int(c) for c in cuts) - {0, A.shape[0]}), A.shape[0]]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        lo, hi = A.indptr[a], A.indptr[b]
        out.append((slice(a, b), sp.csr_matrix((A.data[lo:hi], A.indices[lo:hi], A.indptr[a:b + 1] - lo),
                                               shape=(b - a, A.shape[1]))))
    return out


#: Sparse products of at least this many stored entries in the left factor are split by rows.
PRODUCT_SPLIT_MIN_NNZ = 200_000


def csr_product(A, B):
    """A @ B for CSR matrices, with A's rows split into one block of equal nonzero count per thread
    of dec.parallel (scipy's product releases the GIL) and the blocks' results stacked: the same
    rows as A @ B (measured for pv_stable's P'Q on 2 threads: 2.02 s instead of 2.07 s for the whole
    build at 1M vertices, median of 3; 126 instead of 145 ms fastest of 10 at 98k)."""
    if parallel.THREADS < 2 or A.nnz < PRODUCT_SPLIT_MIN_NNZ:
        return A @ B
    parts = parallel.map_all(lambda block: block[1] @ B, row_blocks(A, parallel.THREADS))
    nnz = np.cumsum([0] + [p.nnz for p in parts])
    idx = np.result_type(*(p.indices.dtype for p in parts), *(p.indptr.dtype for p in parts))
    if nnz[-1] > np.iinfo(np.int32).max:
        idx = np.int64
    indptr = np.concatenate([np.zeros(1, dtype=idx)]
                            + [p.indptr[1:].astype(idx) + o for p, o in zip(parts, nnz[:-1])])
    data = np.concatenate([p.data for p in parts])
    indices = np.concatenate([p.indices.astype(idx, copy=False) for p in parts])
    return sp.csr_matrix((data, indices, indptr), shape=(A.shape[0], B.shape[1]))


def diagonal_positions(A):
    """The positions in A.data of the diagonal entries of a square CSR matrix A, or None when some row
    does not store its diagonal entry exactly once; block by block of rows, like scale_rows."""
    indptr, found = A.indptr, []
    for sl in chunks(A.shape[0], ROW_BLOCK):
        lo, hi = indptr[sl.start], indptr[sl.stop]
        counts = np.diff(indptr[sl.start:sl.stop + 1])
        rows = np.repeat(np.arange(sl.start, sl.stop, dtype=A.indices.dtype), counts)
        hit = np.flatnonzero(A.indices[lo:hi] == rows)
        if len(hit) != sl.stop - sl.start or not np.array_equal(rows[hit], np.arange(sl.start, sl.stop)):
            return None
        found.append(hit + lo)
    return np.concatenate(found) if found else np.zeros(0, dtype=np.int64)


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


def _index_dtype(n):
    return np.int32 if n < np.iinfo(np.int32).max else np.int64


def _wrap_add(a, k, n):
    """(a + k) mod n for 0 <= a < n and 0 <= k < n, elementwise, in a's dtype."""
    out = a + k
    np.subtract(out, n, out=out, where=out >= n)
    return out


def _by_offset(lengths):
    """For consecutive segments of the given lengths: yields (m, the segments longer than m), m = 0, 1, ..
    (a loop over the longest segment's length, each step vectorised over the segments; cheaper than
    materialising segment ids for the short segments of mesh stencils)."""
    lengths = np.asarray(lengths)
    sel = np.flatnonzero(lengths > 0)
    m = 0
    while sel.size:
        yield m, sel
        m += 1
        sel = sel[lengths[sel] > m]


class TwinStencil:
    """Sparse rows that combine per-corner values on a face's vertices with those of the twin corner
    (the same edge seen from the neighbouring face), written straight into CSR arrays without a sort.

    Per-corner values use the flat *corner-vertex layout*, ordered by degree group: face p of group g
    (degree n) owns the n^2 slots ``group_start[g] + p n^2 + i n + k``; corner c = (f, i) owns the n
    slots from ``cv_start[c]``, slot k on vertex k of f (so a group's values are one contiguous
    block: ``vals[group_slice(g)] = blocks.ravel()`` for its (m, n, n) per-face blocks).
    Side c runs from f's local vertex i to i + 1; its twin t (local index j in face g) runs from g's
    j to j + 1, the same two vertices reversed, so the twin's slots j and j + 1 land on the own
    slots i + 1 and i ("shared"), and its other n_g - 2 slots j + 2 .. j + n_g - 1 are the *outer*
    vertices of c. Rows have no duplicate columns where neighbouring faces meet in one edge only;
    duplicates elsewhere are harmless (sparse products and mat-vecs sum them). Topology only.
    """

    def __init__(self, mesh):
        nc = mesh.n_corners
        # every position below is bounded by the layout size sum_f n_f^2 (face rows hold
        # n_f + sum (n_twin - 2) <= sum n_f^2 entries, edge rows fewer): int32 where that fits, from
        # the start (half the memory of int64, and fresh memory is what this costs at 1M vertices)
        total = int(np.sum(mesh.face_degree.astype(np.int64) ** 2))
        pos = _index_dtype(total + nc + 1)
        idx = _index_dtype(mesh.n_vertices)
        cf, deg, off = mesh.corner_face.astype(pos), mesh.face_degree.astype(pos), mesh.face_offsets.astype(pos)
        fv = mesh.face_vertices.astype(idx)
        # corner-vertex layout by group; cv_row_* list the corner rows in layout order
        self.group_start = np.cumsum([0] + [len(g.faces) * g.n * g.n for g in mesh.groups]).astype(pos)
        self._group_base = {id(g): int(b) for g, b in zip(mesh.groups, self.group_start)}
        self.cv_start = np.empty(nc, dtype=pos)
        for g, base in zip(mesh.groups, self.group_start):
            n = g.n
            self.cv_start[g.corners] = (base + (np.arange(len(g.faces), dtype=pos) * (n * n))[:, None]
                                        + np.arange(0, n * n, n, dtype=pos))
        loc = np.arange(nc, dtype=pos)
        loc -= off[cf]
        n_c = deg[cf]
        twin = mesh.corner_twin
        self.inner = inner = twin >= 0
        self.all_inner = bool(inner.all())
        t = np.where(inner, twin, 0).astype(pos)
        n_t = deg[cf[t]]
        loc_t, start_t = loc[t], self.cv_start[t]
        # outer segments: n_t - 2 slots of the twin per inner corner, in corner order
        outer_len = np.where(inner, n_t - 2, 0).astype(pos)
        outer_start = np.cumsum(outer_len, dtype=pos)
        outer_start -= outer_len
        n_outer = int(outer_start[-1] + outer_len[-1]) if nc else 0
        # face rows: [own n_f slots (corner layout) | outer segments of the face's corners]
        face_outer = np.bincount(cf, weights=outer_len, minlength=mesh.n_faces).astype(pos)
        self.face_indptr = np.zeros(mesh.n_faces + 1, dtype=pos)
        np.cumsum(deg + face_outer, out=self.face_indptr[1:])
        # edge rows: one per interior edge, from its first corner c < twin(c): [n_f own | outer]
        first = np.flatnonzero(inner & (np.arange(nc) < twin)).astype(pos)
        self.edge_indptr = np.zeros(len(first) + 1, dtype=pos)
        nf_first, no_first = n_c[first], outer_len[first]
        np.cumsum(nf_first + no_first, out=self.edge_indptr[1:])
        # one buffer for the columns of the face rows, the edge rows and the corner-vertex layout, in
        # that order: users stacking these rows (pv_stable) take it whole instead of concatenating
        n_face, n_edge = int(self.face_indptr[-1]), int(self.edge_indptr[-1])
        self.stacked_cols = np.empty(n_face + n_edge + int(self.group_start[-1]), dtype=idx)
        self.face_cols = self.stacked_cols[:n_face]
        self.edge_cols = self.stacked_cols[n_face:n_face + n_edge]
        self.cv_vertex = self.stacked_cols[n_face + n_edge:]
        outer_vertex = np.empty(n_outer, dtype=idx)

        # three independent parts, side by side on dec.parallel's threads (each writes its own arrays;
        # what only the epilogue below needs is returned)
        def twin_slots():
            # the twin's slots j and j + 1; own slots i and i + 1
            self.twin_slot1 = _wrap_add(loc_t, 1, n_t)
            self.twin_slot1 += start_t
            own_slot_next = _wrap_add(loc, 1, n_c)
            own_slot_next += self.cv_start
            return start_t + loc_t, self.cv_start + loc, own_slot_next

        def face_rows():
            self.outer_src = np.empty(n_outer, dtype=pos)
            row_start = self.face_indptr[cf]
            self.face_own_pos = row_start + loc
            self.face_outer_pos = np.empty(n_outer, dtype=pos)
            # corner c's outer segment starts after f's own slots and the segments of f's earlier corners
            seg_base = row_start
            seg_base += n_c
            seg_base += outer_start
            seg_base -= outer_start[off[cf]]
            for m, sel in _by_offset(outer_len):
                kk = _wrap_add(loc_t[sel], m + 2, n_t[sel])                   # (j + m + 2) mod n_t
                o = outer_start[sel] + m
                self.outer_src[o] = start_t[sel] + kk
                outer_vertex[o] = fv[off[cf[t[sel]]] + kk]
                self.face_outer_pos[o] = seg_base[sel] + m
            self.face_cols[self.face_own_pos] = fv
            self.face_cols[self.face_outer_pos] = outer_vertex

        def edge_rows_and_corner_rows():
            self.cv_row_corner = np.concatenate([g.corners.ravel() for g in mesh.groups]).astype(pos)
            self.cv_row_ptr = np.append(self.cv_start[self.cv_row_corner], self.group_start[-1])
            for g in mesh.groups:
                n = g.n
                self.cv_vertex[self.group_slice(g)] = np.broadcast_to(
                    g.verts.astype(idx)[:, None, :], (len(g.faces), n, n)).ravel()
            n_own = int(nf_first.sum(dtype=np.int64))
            self.edge_own_src = np.empty(n_own, dtype=pos)
            self.edge_own_pos = np.empty(n_own, dtype=pos)
            own_start = np.cumsum(nf_first, dtype=pos)
            own_start -= nf_first
            for k, sel in _by_offset(nf_first):
                self.edge_own_src[own_start[sel] + k] = self.cv_start[first[sel]] + k
                self.edge_own_pos[own_start[sel] + k] = self.edge_indptr[sel] + k
            n_eo = int(no_first.sum(dtype=np.int64))
            edge_outer = np.empty(n_eo, dtype=pos)                               # outer slot index
            self.edge_outer_pos = np.empty(n_eo, dtype=pos)
            eo_start = np.cumsum(no_first, dtype=pos)
            eo_start -= no_first
            for k, sel in _by_offset(no_first):
                edge_outer[eo_start[sel] + k] = outer_start[first[sel]] + k
                self.edge_outer_pos[eo_start[sel] + k] = self.edge_indptr[sel] + nf_first[sel] + k
            self.edge_cols[self.edge_own_pos] = self.cv_vertex[self.edge_own_src]
            return edge_outer, self.edge_indptr[:-1] - self.cv_start[first]   # own slot s of row r: base[r] + s

        _, (edge_outer, base), (twin_slot0, own_slot, own_slot_next) = parallel.run_all(
            face_rows, edge_rows_and_corner_rows, twin_slots)
        self.edge_outer_src = self.outer_src[edge_outer]
        self.edge_cols[self.edge_outer_pos] = outer_vertex[edge_outer]
        # edge rows: where the twin's slots j + 1 and j land (own slots i and i + 1) and where they
        # are read, per row (edge_rows does no index arithmetic)
        self.edge_twin_pos1, self.edge_twin_src1 = base + own_slot[first], self.twin_slot1[first]
        self.edge_twin_pos0, self.edge_twin_src0 = base + own_slot_next[first], twin_slot0[first]
        # face rows: the twin's slot j reaches own slot i + 1, so read it for corner i + 1 from i
        prev = np.empty(nc, dtype=pos)
        prev[mesh.corner_next] = np.arange(nc, dtype=pos)
        self.twin_slot0_from_prev, self.inner_prev = twin_slot0[prev], inner[prev]
        self.cache = {}                                  # patterns built on top of this one, by their users

    def group_slice(self, g, sl=slice(None)):
        """The corner-vertex slots of group g's faces ``sl`` (a contiguous block of len * n^2)."""
        base = self._group_base[id(g)]
        start, stop, _ = sl.indices(len(g.faces))
        return slice(base + start * g.n * g.n, base + stop * g.n * g.n)

    def face_rows(self, own, twin_vals, out=None, own_is_scratch=False):
        """F x V rows: row f = own_f + sum_{c in f} (c's twin's values). ``own`` (C,) is in the corner
        layout (own[off[f] + k] on vertex k of f, already summed over f's corners); ``twin_vals`` is in
        the corner-vertex layout. Returns (data, indices, indptr) as scipy.sparse.csr_matrix takes them;
        ``out``: the array to write the data into; ``own_is_scratch``: ``own`` (float64) may be changed."""
        own = own if own_is_scratch else np.array(own, dtype=np.float64)
        t1, t0 = twin_vals[self.twin_slot1], twin_vals[self.twin_slot0_from_prev]
        if not self.all_inner:                                                   # boundary sides: no twin
            t1[~self.inner] = 0.0
            t0[~self.inner_prev] = 0.0
        own += t1                                                                # slot j + 1 -> own i
        own += t0                                                                # slot j -> own i + 1
        data = np.empty(self.face_indptr[-1]) if out is None else out
        data[self.face_own_pos] = own
        data[self.face_outer_pos] = twin_vals[self.outer_src]
        return data, self.face_cols, self.face_indptr

    def edge_rows(self, vals, out=None):
        """Interior-edge rows, one per interior edge, in the order of its first corner c < twin(c): row
        = the first corner's values + its twin's, both in the corner-vertex layout ``vals``. Returns
        (data, indices, indptr) as scipy.sparse.csr_matrix takes them; ``out``: the array to write the
        data into."""
        data = np.empty(self.edge_indptr[-1]) if out is None else out
        data[self.edge_own_pos] = vals[self.edge_own_src]
        data[self.edge_twin_pos1] += vals[self.edge_twin_src1]
        data[self.edge_twin_pos0] += vals[self.edge_twin_src0]
        data[self.edge_outer_pos] = vals[self.edge_outer_src]
        return data, self.edge_cols, self.edge_indptr

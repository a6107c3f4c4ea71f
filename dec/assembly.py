"""Sparse assembly helpers: chunked per-face loops, a preallocated COO buffer, and TwinStencil
(rows that join each face side to its twin, written straight into CSR).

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


def _index_dtype(n):
    return np.int32 if n < np.iinfo(np.int32).max else np.int64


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
        cf, deg, off = mesh.corner_face, mesh.face_degree, mesh.face_offsets
        nc = len(cf)
        idx = _index_dtype(mesh.n_vertices)
        self.corner_next = mesh.corner_next
        # corner-vertex layout by group; cv_row_* list the corner rows in layout order
        self.group_start = np.cumsum([0] + [len(g.faces) * g.n * g.n for g in mesh.groups])
        self._group_base = {id(g): int(b) for g, b in zip(mesh.groups, self.group_start)}
        self.cv_start = np.empty(nc, dtype=np.int64)
        self.cv_vertex = np.empty(self.group_start[-1], dtype=idx)
        for g, base in zip(mesh.groups, self.group_start):
            n = g.n
            self.cv_start[g.corners] = base + (np.arange(len(g.faces)) * (n * n))[:, None] + np.arange(0, n * n, n)
            self.cv_vertex[self.group_slice(g)] = np.broadcast_to(g.verts[:, None, :], (len(g.faces), n, n)).ravel()
        self.cv_row_corner = np.concatenate([g.corners.ravel() for g in mesh.groups])
        self.cv_row_ptr = np.append(self.cv_start[self.cv_row_corner], self.group_start[-1])
        loc = np.arange(nc) - off[cf]
        n_c = deg[cf]
        twin = mesh.corner_twin
        self.inner = inner = twin >= 0
        t = np.where(inner, twin, 0)
        n_t = deg[cf[t]]
        # the twin's slots j and j + 1; own slots i and i + 1
        self.twin_slot0 = self.cv_start[t] + loc[t]
        self.twin_slot1 = self.cv_start[t] + (loc[t] + 1) % n_t
        self.own_slot = self.cv_start + loc
        self.own_slot_next = self.cv_start + (loc + 1) % n_c
        # outer segments: n_t - 2 slots of the twin per inner corner, in corner order
        outer_len = np.where(inner, n_t - 2, 0)
        outer_start = np.cumsum(outer_len) - outer_len
        n_outer = int(outer_len.sum())
        self.outer_src = np.empty(n_outer, dtype=np.int64)
        outer_vertex = np.empty(n_outer, dtype=idx)
        # face rows: [own n_f slots (corner layout) | outer segments of the face's corners]
        face_outer = np.bincount(cf, weights=outer_len, minlength=mesh.n_faces).astype(np.int64)
        self.face_indptr = np.zeros(mesh.n_faces + 1, dtype=np.int64)
        np.cumsum(deg + face_outer, out=self.face_indptr[1:])
        self.face_own_pos = self.face_indptr[cf] + loc
        self.face_outer_pos = np.empty(n_outer, dtype=np.int64)
        # the outer segment of corner c starts after f's own slots and the segments of f's earlier corners
        seg_base = self.face_indptr[cf] + n_c + outer_start - outer_start[off[cf]]
        for m, sel in _by_offset(outer_len):
            ts = t[sel]
            kk = loc[ts] + m + 2
            kk -= np.where(kk >= n_t[sel], n_t[sel], 0)                          # (j + m + 2) mod n_t
            o = outer_start[sel] + m
            self.outer_src[o] = self.cv_start[ts] + kk
            outer_vertex[o] = mesh.face_vertices[off[cf[ts]] + kk]
            self.face_outer_pos[o] = seg_base[sel] + m
        self.face_cols = np.empty(self.face_indptr[-1], dtype=idx)
        self.face_cols[self.face_own_pos] = mesh.face_vertices
        self.face_cols[self.face_outer_pos] = outer_vertex
        # edge rows: one per interior edge, from its first corner c < twin(c): [n_f own | outer]
        first = np.flatnonzero(inner & (np.arange(nc) < twin))
        self.edge_row_corner, self.edge_row_edge = first, mesh.corner_edge[first]
        self.edge_indptr = np.zeros(len(first) + 1, dtype=np.int64)
        nf_first, no_first = n_c[first], outer_len[first]
        np.cumsum(nf_first + no_first, out=self.edge_indptr[1:])
        n_own = int(nf_first.sum())
        self.edge_own_src = np.empty(n_own, dtype=np.int64)
        self.edge_own_pos = np.empty(n_own, dtype=np.int64)
        own_start = np.cumsum(nf_first) - nf_first
        for k, sel in _by_offset(nf_first):
            self.edge_own_src[own_start[sel] + k] = self.cv_start[first[sel]] + k
            self.edge_own_pos[own_start[sel] + k] = self.edge_indptr[sel] + k
        n_eo = int(no_first.sum())
        src = np.empty(n_eo, dtype=np.int64)
        self.edge_outer_pos = np.empty(n_eo, dtype=np.int64)
        eo_start = np.cumsum(no_first) - no_first
        for k, sel in _by_offset(no_first):
            src[eo_start[sel] + k] = outer_start[first[sel]] + k
            self.edge_outer_pos[eo_start[sel] + k] = self.edge_indptr[sel] + nf_first[sel] + k
        self.edge_outer_src = self.outer_src[src]
        self.edge_cols = np.empty(self.edge_indptr[-1], dtype=idx)
        self.edge_cols[self.edge_own_pos] = self.cv_vertex[self.edge_own_src]
        self.edge_cols[self.edge_outer_pos] = outer_vertex[src]
        self._edge_base = self.edge_indptr[:-1] - self.cv_start[first]   # own slot s of row r: base[r] + s
        self.cache = {}                                  # patterns built on top of this one, by their users
        # every stored index is below the largest layout size: keep them as int32 where that fits
        # (half the memory, and memory traffic is what these arrays cost)
        pos = _index_dtype(max(self.group_start[-1], self.face_indptr[-1], self.edge_indptr[-1], nc + 1))
        for name, value in list(vars(self).items()):
            if isinstance(value, np.ndarray) and value.dtype == np.int64 and name != "corner_next":
                setattr(self, name, value.astype(pos))

    def group_slice(self, g, sl=slice(None)):
        """The corner-vertex slots of group g's faces ``sl`` (a contiguous block of len * n^2)."""
        base = self._group_base[id(g)]
        start, stop, _ = sl.indices(len(g.faces))
        return slice(base + start * g.n * g.n, base + stop * g.n * g.n)

    def face_rows(self, own, twin_vals, out=None):
        """F x V rows: row f = own_f + sum_{c in f} (c's twin's values). ``own`` (C,) is in the corner
        layout (own[off[f] + k] on vertex k of f, already summed over f's corners); ``twin_vals`` is in
        the corner-vertex layout. Returns (data, indices, indptr) as scipy.sparse.csr_matrix takes them;
        ``out``: the array to write the data into."""
        own = np.array(own, dtype=np.float64)
        own += np.where(self.inner, twin_vals[self.twin_slot1], 0.0)            # slot j + 1 -> own i
        own[self.corner_next] += np.where(self.inner, twin_vals[self.twin_slot0], 0.0)   # j -> i + 1
        data = np.empty(self.face_indptr[-1]) if out is None else out
        data[self.face_own_pos] = own
        data[self.face_outer_pos] = twin_vals[self.outer_src]
        return data, self.face_cols, self.face_indptr

    def edge_rows(self, vals, out=None):
        """Interior-edge rows, ordered as ``edge_row_edge``: row = the first corner's values + its
        twin's, both in the corner-vertex layout ``vals``. Returns (data, indices, indptr) as
        scipy.sparse.csr_matrix takes them; ``out``: the array to write the data into."""
        c, base = self.edge_row_corner, self._edge_base
        data = np.empty(self.edge_indptr[-1]) if out is None else out
        data[self.edge_own_pos] = vals[self.edge_own_src]
        data[base + self.own_slot[c]] += vals[self.twin_slot1[c]]
        data[base + self.own_slot_next[c]] += vals[self.twin_slot0[c]]
        data[self.edge_outer_pos] = vals[self.edge_outer_src]
        return data, self.edge_cols, self.edge_indptr

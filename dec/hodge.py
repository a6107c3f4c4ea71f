"""Primal-to-primal Hodge stars and the matching inner products (spec §3).

star0: V -> F, (star a)(f) = |f| (1/n_f) sum_{v in f} a(v)                      (§3.1)
star2: F -> V, (star w)(v) = (1/A_v) sum_{f ∋ v} w(f) / n_f                     (§3.2)
star1: E -> E, per face K_f = -(1/|f|) E_f Bbar_f^T on side values, averaged over the
       m_e in {1, 2} faces adjacent to each edge                                  (§3.3)
"""
import numpy as np
import scipy.sparse as sp

from .incidence import face_vertex_average


def side_vectors(mesh, group):
    """Per-face side data of one degree group (spec §1), cached on the mesh.

    Returns (E, Bbar), both (m, n, 3): E_{f,i} = x_{i+1} - x_i and Bbar_{f,i} = b_{f,i} - c_f with
    b_{f,i} = 1/2 (x_i + x_{i+1}) the side midpoint and c_f the vertex centroid.
    """
    return mesh.side_geometry(group)


def face_star1_blocks(mesh, group):
    """K_f = -(1/|f|) E_f Bbar_f^T, (m, n, n): the per-face 1-form star on side values (spec §3.3).

    Equal to (1/|f|) E_f E_f^T W_n^T by the identity W_n E_f = -Bbar_f (spec §2).
    """
    e, b = side_vectors(mesh, group)
    area = mesh.face_areas[group.faces]
    return np.matmul(e, b.transpose(0, 2, 1)) * (-1.0 / area)[:, None, None]


def star0_matrix(mesh):
    """S0 = diag(|f|) P_FV, F x V (spec §3.1)."""
    return sp.diags(mesh.face_areas) @ face_vertex_average(mesh)


def star2_matrix(mesh):
    """S2 = diag(1/A_v) P_FV^T, V x F (spec §3.2)."""
    return (sp.diags(1.0 / mesh.vertex_areas) @ face_vertex_average(mesh).T).tocsr()


def _assemble_side_blocks(mesh, blocks_of_group, row_weight=None):
    """Sum_f P_f^T B_f P_f over faces for per-face (n x n) blocks on side values, as an E x E matrix.

    P_f is the signed n x E selection alpha_f = P_f alpha; rows may be weighted per edge.
    """
    rows, cols, vals = [], [], []
    for g in mesh.groups:
        s = g.signs if row_weight is None else g.signs * row_weight[g.edges]
        blk = blocks_of_group(g) * s[:, :, None] * g.signs[:, None, :]
        e = g.edges.astype(np.int32)
        rows.append(np.repeat(e, g.n, axis=1).ravel())
        cols.append(np.tile(e, (1, g.n)).ravel())
        vals.append(blk.ravel())
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(mesh.n_edges, mesh.n_edges))


def star1_matrix(mesh):
    """S1 = sum_f diag(1/m) P_f^T K_f P_f, E x E (spec §3.3): the average of the adjacent faces' stars."""
    return _assemble_side_blocks(mesh, lambda g: face_star1_blocks(mesh, g),
                                 row_weight=1.0 / mesh.edge_face_count)


def inner_product_matrix(mesh, k):
    """Gram matrix of the inner products consistent with the stars (spec §3.4, RECON; our choice).

    k = 0: diag(A_v);  k = 1: sum_f (1/|f|) P_f^T Bbar_f Bbar_f^T P_f (= AW11 with lambda = 0, PSD,
    rank 2 per face);  k = 2: diag(1/|f|).
    """
    if k == 0:
        return sp.diags(mesh.vertex_areas).tocsr()
    if k == 2:
        return sp.diags(1.0 / mesh.face_areas).tocsr()
    if k == 1:
        def blocks(g):
            _, b = side_vectors(mesh, g)
            return np.einsum("fid,fkd->fik", b, b) / mesh.face_areas[g.faces][:, None, None]
        return _assemble_side_blocks(mesh, blocks)
    raise ValueError(f"inner products exist for k = 0, 1, 2, not {k}")

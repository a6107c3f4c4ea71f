"""Per-face polygon operators shared by the Laplacian families (spec §9), batched per degree group."""
import numpy as np
import scipy.sparse as sp


def projected_side_vectors(mesh, g):
    """Side vectors Ebar_f of the polygon projected onto the plane ⟂ a_f (spec §9.1), (m, n, 3)."""
    e, _ = mesh.side_geometry(g)
    n = mesh.face_normals[g.faces]
    return e - np.einsum("fid,fd->fi", e, n)[:, :, None] * n[:, None, :]


def kernel_projector(ebar):
    """C_f C_f^T = I - Ebar (Ebar^T Ebar)^+ Ebar^T: the projector onto ker(Ebar_f^T), (m, n, n).

    Ebar_f has rank 2 (a planar closed polygon), so the pseudo-inverse is taken in an in-plane frame.
    """
    m, n, _ = ebar.shape
    u = ebar[:, 0, :] / np.linalg.norm(ebar[:, 0, :], axis=1, keepdims=True)
    w = ebar - np.einsum("fid,fd->fi", ebar, u)[:, :, None] * u[:, None, :]
    k = np.argmax(np.einsum("fid,fid->fi", w, w), axis=1)
    w = w[np.arange(m), k]
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    e2 = np.stack([np.einsum("fid,fd->fi", ebar, u), np.einsum("fid,fd->fi", ebar, w)], axis=2)  # (m, n, 2)
    gram_inv = np.linalg.inv(np.matmul(e2.transpose(0, 2, 1), e2))
    proj = np.matmul(np.matmul(e2, gram_inv), e2.transpose(0, 2, 1))
    return np.eye(n)[None] - proj


def cross_matrix(n):
    """[n]_x for a stack of vectors (m, 3) -> (m, 3, 3)."""
    z = np.zeros(len(n))
    return np.stack([np.stack([z, -n[:, 2], n[:, 1]], 1),
                     np.stack([n[:, 2], z, -n[:, 0]], 1),
                     np.stack([-n[:, 1], n[:, 0], z], 1)], 1)


def side_average(n):
    """A_n, (A u)_i = 1/2 (u_i + u_{i+1}): vertex -> side average (spec §9.2)."""
    return 0.5 * (np.eye(n) + np.roll(np.eye(n), 1, axis=1))


def face_gradients(mesh, g):
    """de Goes–Butts–Desbrun gradient G_f = -(1/|f|) [n_f]_x E_f^T A_f, (m, 3, n) (spec §9.2).

    Exact (and in-plane) for linear functions on planar faces.
    """
    e, _ = mesh.side_geometry(g)
    n = mesh.face_normals[g.faces]
    area = mesh.face_areas[g.faces]
    ntE = np.matmul(cross_matrix(n), e.transpose(0, 2, 1))              # (m, 3, n)
    return -np.matmul(ntE, side_average(g.n)[None]) / area[:, None, None]


def gradient_matrix(mesh):
    """Sparse (3F x V) matrix stacking G_f u per face: rows 3f + d."""
    rows, cols, vals = [], [], []
    for g in mesh.groups:
        G = face_gradients(mesh, g)                                       # (m, 3, n)
        r = (3 * g.faces[:, None] + np.arange(3)[None, :]).astype(np.int64)  # (m, 3)
        rows.append(np.repeat(r[:, :, None], g.n, axis=2).ravel())
        cols.append(np.repeat(g.verts[:, None, :], 3, axis=1).ravel())
        vals.append(G.ravel())
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(3 * mesh.n_faces, mesh.n_vertices))


def interior_edge_faces(mesh):
    """(edges, f1, f2) of the interior edges with their two faces."""
    order = np.argsort(mesh.corner_edge, kind="stable")
    e_sorted = mesh.corner_edge[order]
    interior = np.flatnonzero(mesh.edge_face_count == 2)
    start = np.searchsorted(e_sorted, interior)
    return interior, mesh.corner_face[order[start]], mesh.corner_face[order[start + 1]]

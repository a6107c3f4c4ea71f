"""Per-face polygon operators shared by the Laplacian families (spec §9), batched per degree group."""
import numpy as np
import scipy.sparse as sp


def projected_side_vectors(mesh, g, sl=slice(None)):
    """Side vectors Ebar_f of the polygon projected onto the plane ⟂ a_f (spec §9.1), (m, n, 3)."""
    e = mesh.side_geometry(g)[0][sl]
    n = mesh.face_normals[g.faces[sl]]
    return e - np.einsum("fid,fd->fi", e, n)[:, :, None] * n[:, None, :]


def kernel_projector(ebar, normals):
    """C_f C_f^T = I - Ebar (Ebar^T Ebar)^+ Ebar^T: the projector onto ker(Ebar_f^T), (m, n, n).

    Ebar_f (rows in the plane ⟂ n_f) has rank 2, so the pseudo-inverse is taken in the in-plane frame
    u = Ebar_0/|Ebar_0|, w = n_f x u, with the 2 x 2 Gram inverse in closed form.
    """
    n = ebar.shape[1]
    u = ebar[:, 0, :] / np.linalg.norm(ebar[:, 0, :], axis=1, keepdims=True)
    w = np.cross(normals, u)
    a = np.einsum("fid,fd->fi", ebar, u)                                   # in-plane coordinates
    b = np.einsum("fid,fd->fi", ebar, w)
    gaa, gab, gbb = (a * a).sum(1), (a * b).sum(1), (b * b).sum(1)
    det = gaa * gbb - gab * gab
    ia, ib, ic = gbb / det, -gab / det, gaa / det                            # inverse Gram
    proj = (ia[:, None, None] * a[:, :, None] * a[:, None, :]
            + ib[:, None, None] * (a[:, :, None] * b[:, None, :] + b[:, :, None] * a[:, None, :])
            + ic[:, None, None] * b[:, :, None] * b[:, None, :])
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


def face_gradients(mesh, g, sl=slice(None)):
    """de Goes–Butts–Desbrun gradient G_f = -(1/|f|) [n_f]_x E_f^T A_f, (m, 3, n) (spec §9.2).

    Exact (and in-plane) for linear functions on planar faces. ``sl`` selects a chunk of faces.
    """
    e = mesh.side_geometry(g)[0][sl]
    n = mesh.face_normals[g.faces[sl]]
    area = mesh.face_areas[g.faces[sl]]
    ntE = np.matmul(cross_matrix(n), e.transpose(0, 2, 1))              # (m, 3, n)
    return -np.matmul(ntE, side_average(g.n)[None]) / area[:, None, None]

"""PV Laplacian stabilised against its spurious kernels (spec §8.2; our construction).

    L = Delta_0^PV + M0^-1 (lam_hg S_hg + lam_jump S_jump)

* S_hg = sum_f D_f^T C_f C_f^T D_f: AW11's kernel-completion term (C_f an orthonormal basis of
  ker Ebar_f^T, spec §9.1). It penalises the per-face "hourglass" part of d0 u, the (n - 2)-dimensional
  complement of the side values of linear functions, and so removes the checkerboard modes.
* S_jump = sum_{interior e} w_e <G_f1 u - G_f2 u, nu_e>^2, w_e = 1/2 (|f1| + |f2|), G_f the de Goes
  per-face gradient (spec §9.2), nu_e the unit direction across e in the faces' mean tangent plane.
  It penalises the jump of the normal derivative of the piecewise-constant gradient across each edge
  and removes the odd–even "line" modes, which are linear on every face and escape S_hg. (Spec §8.2
  penalises the whole jump vector; on regular grids the tangential part vanishes and the two agree to
  round-off; the normal part alone already leaves only the true kernel and costs a third to build.)

Both terms vanish on linear functions of a planar mesh, so linear precision (LIN) is kept; both are
dimensionless like the Dirichlet stiffness, so lam_hg, lam_jump are scale-free. Defaults lam_hg = 1,
lam_jump = 0.5, chosen by measurement (docs/laplacians.md): on a noisy UV sphere one step with
dt = 0.5 removes 65 % of the roughness (PV 6 %, AW11 λ=1 62 %), and the interior error of Delta_0 on
regular 64^2 grids is 2.8e-3 on quads (PV 5.5e-3) and 7e-7 on triangles (PV 4.1e-3).

Assembly (one sparse product, no sums of large matrices): L = P Q with the stacked factors
    Q = [-Z ; sqrt(lam_jump W) J ; B]   (faces, interior edges, corners)
    P = [S2 | M0^-1 (sqrt(lam_jump W) J)^T | M0^-1 E_corner]
where row c = (f, i) of B is row i of the face block lam_hg D_f^T C_f C_f^T D_f on f's vertices and
E_corner puts corner c on its vertex, so P Q = -S2 Z + M0^-1 (lam_jump J^T W J + lam_hg S_hg). The
rows of Z and J are written by TwinStencil (dec/assembly.py) straight into CSR without a sort.
"""
import numpy as np
import scipy.sparse as sp

from ..operators import minus_z_rows
from ..assembly import chunks
from .base import assemble_vertex_blocks, coboundary, lumped_mass, register
from .polygon import face_gradients, kernel_projector, projected_side_vectors


def _hourglass_blocks(mesh, g, sl):
    """D_f^T C_f C_f^T D_f for a chunk of faces of group g, (k, n, n)."""
    D = coboundary(g.n)
    P = kernel_projector(projected_side_vectors(mesh, g, sl), mesh.face_normals[g.faces[sl]])
    return np.matmul(np.matmul(D.T[None], P), D[None])


def hourglass_stiffness(mesh):
    """S_hg = sum_f D_f^T C_f C_f^T D_f (V x V, symmetric PSD)."""
    return assemble_vertex_blocks(mesh, lambda g, sl: _hourglass_blocks(mesh, g, sl))


def _jump_corner_values(mesh):
    """Per corner (f, i) on interior edge e, s sqrt(w_e) <nu_e, G_f[:, k]> on f's vertices k (corner-vertex
    layout of TwinStencil; zero on boundary sides), s = +1 for the edge's first corner, -1 for its twin:
    the two corners of e sum to row e of W^1/2 J."""
    st = mesh.twin_stencil
    t = mesh.edge_vectors / mesh.edge_lengths[:, None]
    nsum = mesh.sum_over(mesh.corner_edge, mesh.face_normals[mesh.corner_face], mesh.n_edges)
    nu = np.cross(t, nsum)
    nu /= np.maximum(np.linalg.norm(nu, axis=1), 1e-300)[:, None]
    area_sum = np.bincount(mesh.corner_edge, weights=mesh.face_areas[mesh.corner_face], minlength=mesh.n_edges)
    sqrt_w = np.sqrt(0.5 * area_sum * (mesh.edge_face_count == 2))
    twin_all = mesh.corner_twin
    vals = np.empty(st.group_start[-1])
    for g in mesh.groups:
        for sl in chunks(len(g.faces)):
            G = face_gradients(mesh, g, sl)                               # (k, 3, n)
            corners, edges = g.corners[sl], g.edges[sl]
            twin = twin_all[corners]
            sign = np.where(twin < 0, 0.0, np.where(corners < twin, 1.0, -1.0))
            coef = np.matmul(nu[edges], G) * (sign * sqrt_w[edges])[:, :, None]   # (k, n sides, n verts)
            vals[st.group_slice(g, sl)] = coef.ravel()
    return vals


def gradient_jump_stiffness(mesh):
    """S_jump = J^T W J, (J u)(e) = <G_f1 u - G_f2 u, nu_e> the jump of the face gradients across the
    interior edge e in the direction nu_e ⟂ e (in the mean tangent plane of f1, f2), W = diag(w_e)."""
    data, cols, ptr = mesh.twin_stencil.edge_rows(_jump_corner_values(mesh))
    J = sp.csr_matrix((data, cols, ptr), shape=(len(ptr) - 1, mesh.n_vertices))
    return (J.T.tocsr() @ J).tocsr()


@register("pv_stable", symmetric=False, params={"lam_hg": 1.0, "lam_jump": 0.5}, label="PV stabilised",
          description="PV plus hourglass and gradient-jump penalties: keeps linear precision, no "
                      "spurious kernel; smooths quad noise (the default)")
def pv_stable_laplacian(mesh, lam_hg=1.0, lam_jump=0.5):
    """(Delta_0^PV + M0^-1 (lam_hg S_hg + lam_jump S_jump), M0) (spec §8.2), as the product P Q above."""
    st = mesh.twin_stencil
    nv, nf, nc = mesh.n_vertices, mesh.n_faces, mesh.n_corners
    inv_area = 1.0 / mesh.vertex_areas
    fv = mesh.face_vertices
    z_data, z_cols, z_ptr = minus_z_rows(mesh)
    j_data, j_cols, j_ptr = st.edge_rows(np.sqrt(lam_jump) * _jump_corner_values(mesh)) if lam_jump else \
        (np.zeros(0), np.zeros(0, dtype=st.edge_cols.dtype), np.zeros(1, dtype=np.int64))
    b_data = np.empty(st.group_start[-1])
    for g in mesh.groups:
        for sl in chunks(len(g.faces)):
            blk = lam_hg * _hourglass_blocks(mesh, g, sl)                 # row i = corner (f, i)
            b_data[st.group_slice(g, sl)] = blk.ravel()
    n_rows = nf + (len(j_ptr) - 1) + nc
    Q = sp.csr_matrix((np.concatenate([z_data, j_data, b_data]),
                       np.concatenate([z_cols, j_cols, st.cv_vertex]),
                       np.concatenate([z_ptr, z_ptr[-1] + j_ptr[1:], z_ptr[-1] + j_ptr[-1] + st.cv_row_ptr[1:]])),
                      shape=(n_rows, nv))
    # P by columns (= the rows of Q): S2 on faces, M0^-1 J^T on edges, M0^-1 on corners
    off = mesh.face_offsets
    s2 = inv_area[fv] / mesh.face_degree[mesh.corner_face]
    corner_vertex = fv[st.cv_row_corner]                                  # corner rows in layout order
    P = sp.csc_matrix((np.concatenate([s2, j_data * inv_area[j_cols], inv_area[corner_vertex]]),
                       np.concatenate([fv, j_cols, corner_vertex]).astype(z_cols.dtype),
                       np.concatenate([off, off[-1] + j_ptr[1:], off[-1] + j_ptr[-1] + np.arange(1, nc + 1)])),
                      shape=(nv, n_rows))
    return P.tocsr() @ Q, lumped_mass(mesh)

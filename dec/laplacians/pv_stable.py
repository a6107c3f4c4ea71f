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
"""
import numpy as np
import scipy.sparse as sp

from ..operators import DEC
from ..assembly import COOBuffer, chunks
from .base import assemble_vertex_blocks, coboundary, lumped_mass, register
from .polygon import face_gradients, kernel_projector, projected_side_vectors


def hourglass_stiffness(mesh):
    """S_hg = sum_f D_f^T C_f C_f^T D_f (V x V, symmetric PSD)."""
    def blocks(g, sl):
        D = coboundary(g.n)
        P = kernel_projector(projected_side_vectors(mesh, g, sl), mesh.face_normals[g.faces[sl]])
        return np.matmul(np.matmul(D.T[None], P), D[None])
    return assemble_vertex_blocks(mesh, blocks)


def gradient_jump_stiffness(mesh):
    """S_jump = J^T W J, (J u)(e) = <G_f1 u - G_f2 u, nu_e> the jump of the face gradients across the
    interior edge e in the direction nu_e ⟂ e (in the mean tangent plane of f1, f2), W = diag(w_e).

    Assembled per face: the corner (f, i) on interior edge e writes s <nu_e, G_f[:, k]> at (e, v_k),
    s = +1 for the edge's first corner and -1 for its twin.
    """
    twin_all = mesh.corner_twin
    t = mesh.edge_vectors / mesh.edge_lengths[:, None]
    nsum = mesh.sum_over(mesh.corner_edge, mesh.face_normals[mesh.corner_face], mesh.n_edges)
    nu = np.cross(t, nsum)
    nu /= np.maximum(np.linalg.norm(nu, axis=1), 1e-300)[:, None]
    area_sum = np.bincount(mesh.corner_edge, weights=mesh.face_areas[mesh.corner_face], minlength=mesh.n_edges)
    w = 0.5 * area_sum * (mesh.edge_face_count == 2)
    buf = COOBuffer(sum(len(g.faces) * g.n * g.n for g in mesh.groups), (mesh.n_edges, mesh.n_vertices))
    for g in mesh.groups:
        for sl in chunks(len(g.faces)):
            G = face_gradients(mesh, g, sl)                               # (k, 3, n)
            corners, edges = g.corners[sl], g.edges[sl]
            twin = twin_all[corners]
            sign = np.where(twin < 0, 0.0, np.where(corners < twin, 1.0, -1.0))
            coef = np.matmul(nu[edges], G) * (sign * np.sqrt(w[edges]))[:, :, None]   # (k, n sides, n verts)
            buf.add(edges[:, :, None], g.verts[sl][:, None, :], coef)
    J = buf.tocsr()
    return J.T.tocsr() @ J


@register("pv_stable", symmetric=False, params={"lam_hg": 1.0, "lam_jump": 0.5}, label="PV stabilised",
          description="PV plus hourglass and gradient-jump penalties: keeps linear precision, no "
                      "spurious kernel; smooths quad noise (the default)")
def pv_stable_laplacian(mesh, lam_hg=1.0, lam_jump=0.5):
    """(Delta_0^PV + M0^-1 (lam_hg S_hg + lam_jump S_jump), M0) (spec §8.2)."""
    L = DEC(mesh).laplacian(0)
    S = lam_hg * hourglass_stiffness(mesh)
    if lam_jump:
        S = S + lam_jump * gradient_jump_stiffness(mesh)
    return (L + sp.diags(1.0 / mesh.vertex_areas) @ S).tocsr(), lumped_mass(mesh)

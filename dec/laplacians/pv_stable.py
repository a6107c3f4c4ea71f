"""PV Laplacian stabilised against its spurious kernels (spec §8.2; our construction).

    L = Delta_0^PV + M0^-1 (lam_hg S_hg + lam_jump S_jump)

* S_hg = sum_f D_f^T C_f C_f^T D_f: AW11's kernel-completion term (C_f an orthonormal basis of
  ker Ebar_f^T, spec §9.1). It penalises the per-face "hourglass" part of d0 u, the (n - 2)-dimensional
  complement of the side values of linear functions, and so removes the checkerboard modes.
* S_jump = sum_{interior e} w_e |G_f1 u - G_f2 u|^2, w_e = 1/2 (|f1| + |f2|), G_f the de Goes
  per-face gradient (spec §9.2). It penalises the jump of the piecewise-constant gradient across each
  edge and removes the odd–even "line" modes, which are linear on every face and escape S_hg.

Both terms vanish on linear functions of a planar mesh, so linear precision (LIN) is kept; both are
dimensionless like the Dirichlet stiffness, so lam_hg, lam_jump are scale-free. Defaults lam_hg = 1,
lam_jump = 0.5, chosen by measurement (docs/laplacians.md): on a noisy UV sphere one step with
dt = 0.5 removes 67 % of the roughness (PV 6 %, AW11 λ=1 62 %), and the interior error of Delta_0 on
regular 64^2 grids is 2.8e-3 on quads (PV 5.5e-3) and 7e-7 on triangles (PV 4.1e-3).
"""
import numpy as np
import scipy.sparse as sp

from ..operators import DEC
from .base import assemble_vertex_blocks, coboundary, lumped_mass, register
from .polygon import gradient_matrix, interior_edge_faces, kernel_projector, projected_side_vectors


def hourglass_stiffness(mesh):
    """S_hg = sum_f D_f^T C_f C_f^T D_f (V x V, symmetric PSD)."""
    def blocks(g):
        D = coboundary(g.n)
        P = kernel_projector(projected_side_vectors(mesh, g))
        return np.matmul(np.matmul(D.T[None], P), D[None])
    return assemble_vertex_blocks(mesh, blocks)


def gradient_jump_stiffness(mesh):
    """S_jump = (J G)^T W (J G): J takes the difference of the face gradients across interior edges."""
    edges, f1, f2 = interior_edge_faces(mesh)
    k = len(edges)
    w = 0.5 * (mesh.face_areas[f1] + mesh.face_areas[f2])
    rows = np.repeat(np.arange(3 * k), 2)
    cols = np.stack([3 * f1[:, None] + np.arange(3), 3 * f2[:, None] + np.arange(3)], axis=2).ravel()
    vals = np.tile([1.0, -1.0], 3 * k)
    J = sp.csr_matrix((vals, (rows, cols)), shape=(3 * k, 3 * mesh.n_faces))
    JG = (sp.diags(np.repeat(np.sqrt(w), 3)) @ J @ gradient_matrix(mesh)).tocsr()
    return (JG.T @ JG).tocsr()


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

"""Alexa & Wardetzky 2011 polygon Laplacian (spec §9.1)."""
import numpy as np

from .base import lumped_mass, mass_inverse_times, register, stiffness_from_inner_product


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


def aw11_inner_product(mesh, g, lam):
    """M_f = (1/|f|) Bbar_f Bbar_f^T + lam C_f C_f^T (spec §9.1)."""
    _, b = mesh.side_geometry(g)
    area = mesh.face_areas[g.faces][:, None, None]
    m = np.matmul(b, b.transpose(0, 2, 1)) / area
    if lam:
        m = m + lam * kernel_projector(projected_side_vectors(mesh, g))
    return m


@register("aw11", symmetric=True, params={"lam": 1.0}, label="Alexa–Wardetzky 2011",
          description="Alexa–Wardetzky 2011 (λ): symmetric, PSD, linearly precise on planar faces, "
                      "no spurious kernel for λ > 0; not accurate on jittered meshes")
def aw11_laplacian(mesh, lam=1.0):
    """(M0^-1 S, M0), S = sum_f D_f^T M_f D_f (spec §9.1); cotan on triangles for any λ."""
    S = stiffness_from_inner_product(mesh, lambda g: aw11_inner_product(mesh, g, lam))
    return mass_inverse_times(mesh, S), lumped_mass(mesh)

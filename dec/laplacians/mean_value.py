"""Floater's mean-value Laplacian (Floater 2003; "No free lunch" §2), on polygon meshes.

Weights, for each mesh edge ij seen from vertex i:

    w_ij = (tan(alpha_ij^- / 2) + tan(alpha_ij^+ / 2)) / |x_i - x_j|,

alpha_ij^-+ the angles at x_i between the edge ij and the neighbouring edges of i: on a polygon mesh,
the corner angles at i of the (one or two) faces adjacent to the edge ij (each face corner at i,
between the sides to its previous and next vertex, contributes tan(theta/2) to both of those edges).
Angles are signed with the face normal (theta in (0, 2 pi): reflex corners of non-convex planar faces
give negative tan(theta/2)), which keeps linear precision at interior vertices of planar meshes.
A straight corner (|theta - pi| < 1e-9, e.g. a vertex in the middle of a straight polygon side) makes
the weights infinite; the normalised row below has a finite limit, which is used: at such a vertex only
the straight corners count (each with tan -> 1), so the row becomes the 1-D second difference along
the straight line (the mean-value coordinates of a point on a segment).

The operator uses Floater's barycentric coordinates lambda_ij = w_ij / sum_k w_ik (rows of Lambda sum
to 1) and a local length scale, like the umbrella with the uniform weights replaced by mean-value ones:

    (L u)_i = (4 / l_i^2) (u_i - sum_j lambda_ij u_j),   l_i^2 = mean |e_ij|^2 over the edges at i,

exactly -nabla^2 to leading order on regular quad and equilateral triangle lattices, with L_ii > 0
always. Rows whose coordinates degenerate, |sum_k w_ik| <= 1e-8 sum_k |w_ik| (a degree-2 vertex on a
chain shared by two faces, whose corner angles theta and 2 pi - theta cancel exactly, or cancelling
reflex corners), fall back to tan -> 1 on every corner at i (the scale-dependent umbrella row: the
1-D second difference on a chain vertex, linearly precise only where the chain is straight).
Mass: the project's lumped M0 = diag(A_v) (used only to report S = M0 L; the entry is non-symmetric).
LOC and LIN (planar, interior; also on non-convex faces, signed angles) hold, POS holds on convex
corners; SYM (w_ij != w_ji) and PSD fail. Reflex or folded corners (non-convex or badly non-planar
faces) give negative weights.
"""
import numpy as np
import scipy.sparse as sp

from .base import lumped_mass, register

#: corner angles within this distance of pi count as straight
STRAIGHT_EPS = 1e-9
#: rows with |sum_k w_ik| below this fraction of sum_k |w_ik| are degenerate
DEN_FLOOR = 1e-8


def mean_value_weights(mesh):
    """(W, s): the V x V sparse matrix of the w_ij (zero diagonal) and its row sums s_i (nV,)."""
    x = mesh.vertices
    fv = mesh.face_vertices
    nxt = mesh.corner_next
    prv = np.empty_like(nxt)
    prv[nxt] = np.arange(len(nxt))
    i, jn, jp = fv, fv[nxt], fv[prv]
    a, b = x[jn] - x[i], x[jp] - x[i]                     # sides to the next and previous vertex
    la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    cr = np.cross(a, b)
    sin = np.linalg.norm(cr, axis=1)
    sin = np.where(np.einsum("cd,cd->c", cr, mesh.face_normals[mesh.corner_face]) < 0, -sin, sin)
    theta = np.mod(np.arctan2(sin, np.einsum("cd,cd->c", a, b)), 2.0 * np.pi)
    straight = np.abs(theta - np.pi) < STRAIGHT_EPS
    nv = mesh.n_vertices
    t = np.tan(0.5 * np.where(straight, 0.0, theta))
    # the limit of the normalised row where a corner at i is straight: only straight corners count
    has_straight = np.bincount(i, weights=straight, minlength=nv) > 0
    t = np.where(has_straight[i], straight.astype(np.float64), t)
    W = _weights(i, jn, jp, t, la, lb, nv)
    total = np.asarray(W.sum(axis=1)).ravel()
    flat = ~(np.abs(total) > DEN_FLOOR * np.asarray(abs(W).sum(axis=1)).ravel())
    if flat.any():
        W = _weights(i, jn, jp, np.where(flat[i], 1.0, t), la, lb, nv)
        total = np.asarray(W.sum(axis=1)).ravel()
    return W, total


def _weights(i, jn, jp, t, la, lb, nv):
    return sp.csr_matrix((np.concatenate([t / la, t / lb]), (np.concatenate([i, i]), np.concatenate([jn, jp]))),
                         shape=(nv, nv))


@register("mean_value", symmetric=False, label="Mean value (Floater)",
          description="Floater mean-value weights: positive on convex corners, linearly precise, local; "
                      "non-symmetric (fails SYM and PSD); negative weights at reflex corners of non-convex faces")
def mean_value_laplacian(mesh):
    """(L, M0), L = diag(4 / l_i^2) (I - diag(1/s) W) (module docstring)."""
    W, total = mean_value_weights(mesh)
    deg = np.bincount(mesh.edges.ravel(), minlength=mesh.n_vertices)
    l2 = np.bincount(mesh.edges.ravel(), weights=np.repeat(mesh.edge_lengths ** 2, 2),
                     minlength=mesh.n_vertices) / deg
    scale = 4.0 / l2
    L = sp.diags(scale) - sp.diags(scale / total) @ W
    return L.tocsr(), lumped_mass(mesh)

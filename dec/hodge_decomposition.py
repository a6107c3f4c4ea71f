"""Helmholtz–Hodge decomposition of 1-forms on polygon meshes (spec §6.2; the solve is our choice).

    omega = d0 alpha + W^-1 d1^T mu + gamma          (exact + coexact + harmonic)

is the W-orthogonal Hodge decomposition of the cochain complex V --d0--> E --d1--> F for a symmetric
positive definite 1-form inner product W (``inner``):
* "aw11" (default): Alexa–Wardetzky's polygon inner product, sum_f (1/|f|) Bbar Bbar^T + C C^T per face
  (PV's own 1-form inner product of spec §3.4 plus the kernel completion that makes it definite; exact
  for constant fields on planar faces, so the parts converge on irregular meshes too);
* "dual": the diagonal barycentric-dual star w_e = |e*| / |e| (e* from the adjacent face centroids to
  the edge midpoint). Fastest, but consistent only where the dual is orthogonal (regular grids): on a
  0.2-jittered torus the parts plateau at ~20 % error.
The potentials solve SPD systems by conjugate gradients:

    (d0^T W d0) alpha = d0^T W omega                 (for "aw11" this is the AW11 stiffness)
    (d1 W^-1 d1^T) mu = d1 omega                     (Schur complement; W^-1 by an inner CG for "aw11")

and, for any mesh, exactly (to solver tolerance where a solve is involved):
* d1 (d0 alpha) = 0 (exact part is closed: exactly, integer incidence);
* the three parts are mutually W-orthogonal (<d0 a, W^-1 d1^T m>_W = a^T d0^T d1^T m = 0 exactly);
* gamma is closed (d1 gamma = 0) and W-coclosed (d0^T W gamma = 0);
* the harmonic space has dimension b1 = |E| - rank d1 - rank d0 (2 genus on closed orientable
  surfaces; on a connected surface with b > 0 boundary loops, 2 genus + b - 1: these gamma satisfy
  the "absolute" boundary conditions, no flux through the boundary).
The coexact potential is reported as the 2-form beta = mu (so coexact = W^-1 d1^T beta, the
W-adjoint codifferential delta_W beta). PV's own codifferential delta_1 = -star2 d1 star1 is *not* the
W-adjoint (its stars do not square to -1, spec §3.2, §8.1), so delta_1^PV of the coexact and harmonic
parts is not zero; it is measured and returned (``residuals``) to show the difference.
"""
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from .mesh import PolyMesh
from .operators import DEC
from .solvers import SolverError, solve


@dataclass
class HodgeDecomposition:
    """Parts of omega (1-forms, nE), potentials and the measured identities (relative to ||omega||)."""
    exact: np.ndarray
    coexact: np.ndarray
    harmonic: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    residuals: dict = field(default_factory=dict)


def dual_edge_weights(mesh):
    """w_e = |e*| / |e| with |e*| the sum over adjacent faces of |c_f - midpoint(e)| (barycentric dual)."""
    mid = mesh.edge_midpoints[mesh.corner_edge]
    d = np.linalg.norm(mesh.face_centroids[mesh.corner_face] - mid, axis=1)
    dual = np.bincount(mesh.corner_edge, weights=d, minlength=mesh.n_edges)
    return dual / mesh.edge_lengths


def betti1(mesh):
    """b1 = |E| - rank d1 - rank d0 from the topology: rank d0 = |V| - components, rank d1 = |F| minus the
    number of closed components (each closed orientable component has one relation among its faces)."""
    count, label = mesh.vertex_components
    face_label = label[mesh.face_vertices[mesh.face_offsets[:-1]]]
    open_comp = np.zeros(count, dtype=bool)
    open_comp[label[mesh.edges[mesh.boundary_edges, 0]]] = True
    closed = int(np.sum(~open_comp[np.unique(face_label)]))
    return mesh.n_edges - (mesh.n_faces - closed) - (mesh.n_vertices - count)


def _potential(A, rhs, labels, tol):
    """Solve A x = rhs for a graph Laplacian A whose kernel is the constants on each component of
    ``labels``: gauge-fix one unknown per component (x = 0 there), then remove the mean per component."""
    n = A.shape[0]
    first = np.unique(labels, return_index=True)[1]
    keep = np.ones(n, dtype=bool)
    keep[first] = False
    x = np.zeros(n)
    if keep.any():
        idx = np.flatnonzero(keep)
        x[idx] = solve(A[idx][:, idx], rhs[idx], spd=True, rtol=tol)
    means = np.bincount(labels, weights=x) / np.bincount(labels)
    return x - means[labels]


def inner_product(mesh, inner="aw11"):
    """The SPD 1-form Gram matrix W of ``inner`` (module docstring), E x E sparse."""
    if inner == "aw11":
        from .laplacians.aw11 import aw11_one_form_inner_product
        return aw11_one_form_inner_product(mesh, 1.0)
    if inner == "dual":
        return sp.diags(dual_edge_weights(mesh)).tocsr()
    raise ValueError(f"inner must be 'aw11' or 'dual', not {inner!r}")


class _InverseGram(sla.LinearOperator):
    """x -> W^-1 x by Jacobi-preconditioned CG (W is mass-like: well conditioned, few iterations)."""

    def __init__(self, W, tol):
        super().__init__(np.float64, W.shape)
        self.W, self.tol = W, tol
        self.diagonal_only = W.nnz == W.shape[0]
        self.dinv = 1.0 / W.diagonal()

    def _matvec(self, x):
        x = np.ravel(x)
        if self.diagonal_only:
            return self.dinv * x
        return solve(self.W, x, spd=True, rtol=self.tol, x0=self.dinv * x)


def hodge_decomposition(mesh, omega, *, inner="aw11", components=3, tol=1e-10):
    """Decompose a 1-form ``omega`` (nE,) into exact, coexact and harmonic parts (module docstring).

    ``components=2`` folds the harmonic part into the coexact one (omega = exact + rest).
    ``residuals``: |A x|_max / (|A|_inf |omega|_max) for A x = d1 exact, d1 harmonic, d0^T W harmonic
    (W-coclosedness), delta_1^PV coexact and delta_1^PV harmonic (not zero by design, see the module
    docstring); the W-cosines between the parts; and |exact + coexact + harmonic - omega|_max / |omega|_max.
    """
    if not isinstance(mesh, PolyMesh):
        raise TypeError("hodge_decomposition needs a dec.PolyMesh")
    omega = np.asarray(omega, dtype=np.float64)
    if omega.shape != (mesh.n_edges,):
        raise ValueError(f"omega must be a 1-form with {mesh.n_edges} edge values, got shape {omega.shape}")
    if components not in (2, 3):
        raise ValueError("components must be 2 or 3")
    ops = DEC(mesh)
    W = inner_product(mesh, inner)
    d0, d1 = ops.d0, ops.d1
    _, vlabel = mesh.vertex_components
    alpha = _potential((d0.T @ W @ d0).tocsr(), d0.T @ (W @ omega), vlabel, tol)
    exact = d0 @ alpha
    flabel = _face_components(mesh)
    Winv = _InverseGram(W, tol * 1e-2)
    beta = _face_potential(mesh, d1, Winv, d1 @ omega, flabel, tol)
    coexact = Winv @ (d1.T @ beta)
    harmonic = omega - exact - coexact
    if components == 2:
        coexact, harmonic = coexact + harmonic, np.zeros_like(harmonic)
    scale = max(np.abs(omega).max(), 1e-300)
    delta1 = ops.codifferential(1)
    codiff_W = (d0.T @ W).tocsr()

    def rel(A, x):                         # |A x|_max / (|A|_inf |omega|_max): 1 = no cancellation at all
        return float(np.abs(A @ x).max() / (abs(A).sum(axis=1).max() * scale))

    res = {
        "d1_exact": rel(d1, exact),
        "d1_harmonic": rel(d1, harmonic),
        "codiff_W_harmonic": rel(codiff_W, harmonic),
        "codiff_pv_coexact": rel(delta1, coexact),
        "codiff_pv_harmonic": rel(delta1, harmonic),
        "sum": float(np.abs(exact + coexact + harmonic - omega).max() / scale),
    }
    for a, b, name in ((exact, coexact, "cos_exact_coexact"), (exact, harmonic, "cos_exact_harmonic"),
                       (coexact, harmonic, "cos_coexact_harmonic")):
        na, nb = np.sqrt(a @ (W @ a)), np.sqrt(b @ (W @ b))
        res[name] = float(abs(a @ (W @ b)) / (na * nb)) if na > 0 and nb > 0 else 0.0
    return HodgeDecomposition(exact, coexact, harmonic, alpha, beta, res)


def _face_components(mesh):
    _, label = mesh.vertex_components
    return label[mesh.face_vertices[mesh.face_offsets[:-1]]]


def _face_potential(mesh, d1, Winv, rhs, flabel, tol):
    """mu with (d1 W^-1 d1^T) mu = d1 omega by CG on the Schur complement, preconditioned by the
    inverse diagonal of d1 diag(W)^-1 d1^T; gauge-fixed (one face per closed component, zero mean)."""
    count = flabel.max() + 1
    open_comp = np.zeros(count, dtype=bool)
    _, vlabel = mesh.vertex_components
    open_comp[vlabel[mesh.edges[mesh.boundary_edges, 0]]] = True
    closed_faces = ~open_comp[flabel]
    n = d1.shape[0]
    keep = np.ones(n, dtype=bool)
    if closed_faces.any():
        first = np.unique(np.where(closed_faces, flabel, -1), return_index=True)[1]
        first = first[closed_faces[first]]
        keep[first] = False
    mu = np.zeros(n)
    idx = np.flatnonzero(keep)
    D = d1[idx]                                                          # rows of the kept faces
    schur = sla.LinearOperator((len(idx), len(idx)), matvec=lambda m: D @ (Winv @ (D.T @ np.ravel(m))),
                               dtype=np.float64)
    pdiag = np.asarray((D.multiply(D)) @ Winv.dinv).ravel()
    x, info = sla.cg(schur, rhs[idx], rtol=tol, atol=0.0, maxiter=20 * len(idx) + 100,
                     M=sla.LinearOperator(schur.shape, matvec=lambda m: np.ravel(m) / pdiag, dtype=np.float64))
    if info != 0:
        raise SolverError(f"the coexact potential did not converge (CG info {info})")
    mu[idx] = x
    if closed_faces.any():
        lab = np.where(closed_faces, flabel, count)
        means = np.bincount(lab, weights=mu, minlength=count + 1) / np.maximum(np.bincount(lab, minlength=count + 1), 1)
        means[count] = 0.0
        mu = mu - means[lab]
    return mu


def harmonic_basis(mesh, *, inner="aw11", tol=1e-10, seed=0):
    """A W-orthonormal basis (nE, b1) of the harmonic 1-forms: closed and W-coclosed (module docstring).

    Harmonic parts of b1 + 4 random 1-forms, orthonormalised in W by an SVD and truncated to rank b1
    (the rank is checked: a singular value gap below 1e-6 raises SolverError).
    """
    b1 = betti1(mesh)
    if b1 == 0:
        return np.zeros((mesh.n_edges, 0))
    rng = np.random.default_rng(seed)
    H = np.stack([hodge_decomposition(mesh, rng.standard_normal(mesh.n_edges), inner=inner, tol=tol).harmonic
                  for _ in range(b1 + 4)], axis=1)
    W = inner_product(mesh, inner)
    evals, evecs = np.linalg.eigh(H.T @ (W @ H))                           # W-Gram of the samples
    evals, evecs = evals[::-1], evecs[:, ::-1]
    if evals[b1 - 1] < 1e-10 * evals[0] or (len(evals) > b1 and evals[b1] > 1e-10 * evals[0]):
        raise SolverError(f"harmonic space rank does not match b1 = {b1} (Gram eigenvalues {evals[:b1 + 1]})")
    return H @ (evecs[:, :b1] / np.sqrt(evals[:b1]))

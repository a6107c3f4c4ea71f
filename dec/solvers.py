"""The one place that chooses and runs sparse linear solvers.

Measured on a 98k-vertex noisy quad sphere, one backward-Euler system (I + dt L) with 3 right-hand
sides (benchmarks/solvers.py; 2-core machine):

| system | SuperLU COLAMD | SuperLU MMD(A^T+A) | BiCGSTAB + Jacobi | GMRES(50) + Jacobi |
|---|---|---|---|---|
| PV, dt = 0.5 h^2  | 13.8 s | 5.1 s | 0.10 s | 0.22 s |
| PV, dt = 10 h^2   | 13.2 s | 4.0 s | 0.47 s | 1.5 s |
| AW11, dt = 0.5 h^2 | 2.2 s | 0.84 s | 0.22 s | 0.98 s |

So: symmetric positive definite systems use conjugate gradients, others BiCGSTAB, both with a Jacobi
preconditioner and a relative residual tolerance; SuperLU (MMD on A^T + A) is the fallback when the
Krylov method does not converge, for systems small enough to factor.
"""
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

DEFAULT_RTOL = 1e-10
MAX_DIRECT_ROWS = 400_000      # above this SuperLU fill-in makes a factorisation too slow or too big
MAX_SPD_DIRECT_ROWS = 1_000_000   # symmetric mode (MMD on A^T + A, no pivoting) scales further: 4 s at 400k


class SolverError(RuntimeError):
    """A linear solve failed (singular system, no convergence, non-finite result)."""


def solve(A, B, *, spd=False, rtol=DEFAULT_RTOL, atol=0.0, maxiter=None, x0=None):
    """Solve A X = B for a sparse square A and B of shape (n,) or (n, k); returns X like B.

    ``spd``: A is symmetric positive definite (CG); otherwise BiCGSTAB. Both Jacobi-preconditioned,
    stopping per column at ||A x - b|| <= max(rtol ||b||, atol); on non-convergence falls back to
    SuperLU where feasible. Raises SolverError when no method produces a finite solution within
    tolerance.
    """
    A = sp.csr_matrix(A)
    B = np.asarray(B, dtype=np.float64)
    cols = B.reshape(len(B), -1)
    X0 = None if x0 is None else np.asarray(x0, dtype=np.float64).reshape(cols.shape)
    if not (np.isfinite(A.data).all() and np.isfinite(cols).all()):
        raise SolverError("the linear system has non-finite entries")
    diag = A.diagonal()
    if np.any(diag == 0):
        raise SolverError(f"the system matrix has {int(np.sum(diag == 0))} zero diagonal entries")
    jacobi = sla.LinearOperator(A.shape, matvec=lambda x: x / diag, dtype=np.float64)
    method = sla.cg if spd else sla.bicgstab
    maxiter = maxiter or max(1000, 10 * int(np.sqrt(A.shape[0])))
    out = np.empty_like(cols)
    failed = []
    for k in range(cols.shape[1]):
        b = cols[:, k]
        if not b.any():
            out[:, k] = 0.0
            continue
        x, info = method(A, b, x0=None if X0 is None else X0[:, k], rtol=rtol, atol=atol,
                         maxiter=maxiter, M=jacobi)
        tol = _relative_tolerance(b, rtol, atol)
        if info != 0 or not np.isfinite(x).all() or _residual(A, x, b) > 10 * tol:
            failed.append(k)
        out[:, k] = x
    if failed:
        out[:, failed] = _direct(A, cols[:, failed], min(_relative_tolerance(cols[:, k], rtol, atol) for k in failed))
    return out.reshape(B.shape)


def _relative_tolerance(b, rtol, atol):
    """The relative residual that max(rtol ||b||, atol) allows for this right-hand side."""
    bn = np.linalg.norm(b)
    return max(rtol, atol / bn) if bn > 0 else np.inf


def _residual(A, x, b):
    r, bn = np.linalg.norm(A @ x - b), np.linalg.norm(b)
    return float(r / bn) if bn > 0 else (0.0 if r == 0 else np.inf)


def _direct(A, cols, rtol):
    n = A.shape[0]
    if n > MAX_DIRECT_ROWS:
        raise SolverError(f"the iterative solver did not converge on a {n}-row system "
                          f"(try a smaller time step)")
    try:
        lu = sla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")
        x = lu.solve(cols)
    except RuntimeError as exc:                   # SuperLU: "Factor is exactly singular"
        raise SolverError(f"the system is singular: {exc}") from exc
    res = max(_residual(A, x[:, k], cols[:, k]) for k in range(cols.shape[1]))
    if not np.isfinite(x).all() or res > 1e3 * rtol:
        raise SolverError(f"the system is singular or ill-conditioned (relative residual {res:.1e})")
    return x


def spd_factorization(A, *, rtol=DEFAULT_RTOL, max_direct_rows=MAX_SPD_DIRECT_ROWS):
    """A reusable solver for a symmetric positive definite A: ``f(B) -> X``.

    Up to ``max_direct_rows`` a SuperLU factorisation in symmetric mode (MMD on A^T + A, no pivoting:
    measured 0.5 s at 100k and 4 s at 400k rows for a mesh Laplacian; docs/solvers.md), reused for
    every right-hand side — the fit for several solves with one matrix. Above it, Jacobi-CG per call.
    """
    A = sp.csc_matrix(A)
    if A.shape[0] <= max_direct_rows:
        try:
            lu = sla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                          options={"SymmetricMode": True})
            return lambda B: lu.solve(np.asarray(B, dtype=np.float64))
        except RuntimeError:
            pass                                         # singular in floating point: iterate instead
    return lambda B: solve(A, B, spd=True, rtol=rtol)


def square_shift_solver(mass, S, eps, *, rtol=DEFAULT_RTOL, max_direct_rows=MAX_SPD_DIRECT_ROWS):
    """A reusable solver ``f(Y) -> X`` of (M + eps S M^-1 S) X = Y for a diagonal M = diag(mass) > 0,
    a symmetric S and eps >= 0 (a fourth-order, e.g. hyperviscous, implicit step).

    M + eps S M^-1 S = (M + i a S) M^-1 (M - i a S) with a = sqrt(eps), and the second factor is the
    complex conjugate of the first, so one complex LU of the sparse M + i a S (the pattern of S, not
    of S M^-1 S: measured 0.9 s against 3.9 s for the real factorisation at 51k rows) solves it:
    Z = (M + i a S)^-1 Y, X = conj((M + i a S)^-1 conj(M Z)), real up to round-off. Above
    ``max_direct_rows`` Jacobi-CG on the real system.
    """
    mass = np.asarray(mass, dtype=np.float64)
    S = sp.csc_matrix(S)
    n = len(mass)
    shape = lambda y: mass.reshape((-1,) + (1,) * (np.ndim(y) - 1))
    if n <= max_direct_rows:
        C = (sp.diags(mass.astype(np.complex128)) + (1j * np.sqrt(eps)) * S).tocsc()
        try:
            lu = sla.splu(C, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        except RuntimeError as exc:
            raise SolverError(f"the damping system is singular: {exc}") from exc

        def direct(Y):
            Z = lu.solve(np.asarray(Y, dtype=np.complex128))
            return np.conj(lu.solve(np.conj(shape(Z) * Z))).real
        return direct
    A = (sp.diags(mass) + eps * (S @ sp.diags(1.0 / mass) @ S)).tocsr()
    return lambda Y: solve(A, Y, spd=True, rtol=rtol, x0=np.asarray(Y) / shape(Y))

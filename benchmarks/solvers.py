"""Sparse solver choice for one backward-Euler smoothing system (I + tau L) X = V (dec/solvers.py).

On a noisy 98k-vertex quad sphere (cube sphere n = 128, radial noise 0.3 x mean edge), for the PV,
stabilised PV and AW11 Laplacians and tau = dt hbar^2 with dt = 0.5 and 10, times SuperLU (COLAMD and
MMD on A^T + A), Jacobi-preconditioned BiCGSTAB and GMRES(50) at relative residual 1e-10, 3 columns.

Run from the repository root:  .venv/bin/python benchmarks/solvers.py
"""
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as sla  # noqa: E402

import dec  # noqa: E402
from dec import primitives as P  # noqa: E402


def krylov(method, A, B, **kw):
    d = A.diagonal()
    jacobi = sla.LinearOperator(A.shape, matvec=lambda x: x / d)
    return np.stack([method(A, B[:, k], x0=B[:, k], M=jacobi, rtol=1e-10, atol=0.0, **kw)[0]
                     for k in range(B.shape[1])], axis=1)


SOLVERS = {
    "SuperLU COLAMD": lambda A, B: sla.splu(A.tocsc(), permc_spec="COLAMD").solve(B),
    "SuperLU MMD(AᵀA)": lambda A, B: sla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(B),
    "BiCGSTAB + Jacobi": lambda A, B: krylov(sla.bicgstab, A, B),
    "GMRES(50) + Jacobi": lambda A, B: krylov(sla.gmres, A, B, restart=50),
}


def main():
    m = P.cube_sphere(128)
    rng = np.random.default_rng(0)
    m = m.with_vertices(m.vertices * (1 + 0.3 * m.mean_edge_length * rng.standard_normal((m.n_vertices, 1))))
    print(f"{m}\n")
    print("| system | " + " | ".join(SOLVERS) + " |")
    print("|---|" + "---|" * len(SOLVERS))
    for name in ("pv", "pv_stable", "aw11"):
        L, _ = dec.LAPLACIANS[name](m)
        for dt in (0.5, 10.0):
            A = (sp.identity(m.n_vertices, format="csr") + dt * m.mean_edge_length ** 2 * L).tocsr()
            cells = []
            for solver in SOLVERS.values():
                t = time.perf_counter()
                X = solver(A, m.vertices)
                res = np.linalg.norm(A @ X - m.vertices) / np.linalg.norm(m.vertices)
                cells.append(f"{time.perf_counter() - t:.2f} s" + ("" if res < 1e-8 else f" (res {res:.0e})"))
            print(f"| {name}, dt = {dt:g} h² | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

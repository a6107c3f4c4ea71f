"""Lie advection of k-forms along a fixed vector field (spec §6.3; seed 000 "Lie advection").

    d beta / dt + L_X beta = 0,        L_X = i_X d + d i_X  (the core's sparse lie_matrix, spec §5)

L_X is assembled once for the fixed flow X, so a step is sparse mat-vecs (explicit schemes) or one
sparse solve with a factorisation reused for every step (Crank–Nicolson). Schemes:

* "euler"  beta <- beta - dt L beta (the paper's). Pure transport has (nearly) imaginary eigenvalues,
  so forward Euler amplifies every mode a little each step: usable only for dt well below the CFL
  step, and it drifts even there.
* "rk4"    classical Runge–Kutta 4: stable for dt |lambda| <= 2.8 on the imaginary axis, 4th order.
* "crank_nicolson"  (I + dt/2 L) beta_{n+1} = (I - dt/2 L) beta_n: A-stable (no step limit),
  2nd order, conserves the energy of exactly skew modes.

The CFL step h_f / |u_f| (u_f = X^sharp per face, h_f the face's shortest side) bounds how far the
flow carries a value per step; explicit schemes whose dt exceeds ``CFL_FACTOR[scheme]`` CFL steps are
split into equal sub-steps, with a warning.
"""
import math
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from .hodge import inner_product_matrix
from .operators import DEC
from .solvers import MAX_DIRECT_ROWS, SolverError, solve

SCHEMES = ("euler", "rk4", "crank_nicolson")
#: explicit step limit in CFL steps; Crank–Nicolson is unconditionally stable (no sub-steps)
CFL_FACTOR = {"euler": 0.2, "rk4": 1.0, "crank_nicolson": math.inf}


class AdvectionWarning(UserWarning):
    """dt exceeded the stable explicit step and was split into sub-steps."""


class AdvectionStates(list):
    """The recorded states (initial first); ``diagnostics[i]`` describes state i, ``times[i]`` its time,
    ``substeps`` the sub-steps per step actually used, ``cfl_step`` the CFL step of the flow."""

    diagnostics: list
    times: list
    substeps: int
    cfl_step: float


def cfl_time_step(mesh, X_flat):
    """min over faces of (shortest side of f) / |X^sharp_f|: the time the flow needs to cross a face."""
    u = np.linalg.norm(DEC(mesh).sharp(X_flat), axis=1)
    side = np.empty(mesh.n_faces)
    for g in mesh.groups:
        side[g.faces] = np.linalg.norm(mesh.side_geometry(g)[0], axis=2).min(axis=1)
    with np.errstate(divide="ignore"):
        t = side / u
    return float(t.min()) if np.isfinite(t).any() else math.inf


def diagnostics(mesh, beta, k, mass=None):
    """Conserved / drift quantities of a state: k = 0: per channel integral sum_v A_v beta_v, L2 norm
    (sum A_v beta^2)^1/2, min, max; k = 1: L2 norm in the 1-form inner product (spec §3.4) and max|.|."""
    beta = np.asarray(beta, dtype=np.float64)
    if k == 0:
        a = mesh.vertex_areas
        b = beta.reshape(len(beta), -1)
        return {"integral": (a @ b).tolist(), "l2": np.sqrt(a @ (b * b)).tolist(),
                "min": b.min(axis=0).tolist(), "max": b.max(axis=0).tolist()}
    M = mass if mass is not None else inner_product_matrix(mesh, 1)
    b = beta.reshape(len(beta), -1)
    return {"l2": np.sqrt(np.einsum("ec,ec->c", b, M @ b)).tolist(), "max_abs": np.abs(b).max(axis=0).tolist()}


def advect(mesh, X, beta, k, *, dt, steps, scheme="euler", record_every=1, max_substeps=1000):
    """Advect the k-form(s) ``beta`` (k = 0: (nV,) or (nV, c) channels, e.g. RGB; k = 1: (nE,) or
    (nE, c)) along X for ``steps`` steps of ``dt`` (module docstring); returns AdvectionStates.

    X: a callable P -> (m, 3), per-vertex (nV, 3) vectors, or its flat 1-form (nE,).
    Raises ValueError for bad arguments and SolverError when Crank–Nicolson's solve fails.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, not {scheme!r}")
    k = int(k)
    if k not in (0, 1):
        raise ValueError(f"advect handles 0-forms and 1-forms, not {k}-forms")
    dt, steps, record_every = float(dt), int(steps), int(record_every)
    if not math.isfinite(dt) or dt < 0 or steps < 0 or record_every < 1:
        raise ValueError("need dt >= 0 (finite), steps >= 0 and record_every >= 1")
    ops = DEC(mesh)
    Xf = ops.as_flat(X)
    n = mesh.n_vertices if k == 0 else mesh.n_edges
    state = np.array(beta, dtype=np.float64)
    if state.shape[:1] != (n,) or not np.isfinite(state).all():
        raise ValueError(f"a {k}-form needs {n} finite values along its first axis, got shape {state.shape}")
    L = ops.lie_matrix(Xf, k)
    cfl = cfl_time_step(mesh, Xf)
    limit = CFL_FACTOR[scheme] * cfl
    sub = 1 if dt <= limit else math.ceil(dt / limit)
    if sub > max_substeps:
        raise ValueError(f"dt = {dt:g} is {dt / cfl:.0f} CFL steps ({cfl:.3g}); {scheme} would need {sub} "
                         f"sub-steps per step (limit {max_substeps}): use crank_nicolson or a smaller dt")
    if sub > 1:
        warnings.warn(f"dt = {dt:g} exceeds the stable {scheme} step ({limit:.3g} = {CFL_FACTOR[scheme]:g} CFL "
                      f"steps): each step is split into {sub} sub-steps", AdvectionWarning, stacklevel=2)
    h = dt / sub
    step = _stepper(L, h, scheme)
    mass = None if k == 0 else inner_product_matrix(mesh, 1)
    out = AdvectionStates([state.copy()])
    out.diagnostics, out.times, out.substeps, out.cfl_step = [diagnostics(mesh, state, k, mass)], [0.0], sub, cfl
    for i in range(1, steps + 1):
        for _ in range(sub):
            state = step(state)
        if not np.isfinite(state).all():
            raise SolverError(f"step {i}: the advected form became non-finite (dt too large for {scheme})")
        if i % record_every == 0 or i == steps:
            out.append(state.copy())
            out.diagnostics.append(diagnostics(mesh, state, k, mass))
            out.times.append(i * dt)
    return out


def _stepper(L, h, scheme):
    if scheme == "euler":
        return lambda b: b - h * (L @ b)
    if scheme == "rk4":
        def rk4(b):
            k1 = -(L @ b)
            k2 = -(L @ (b + 0.5 * h * k1))
            k3 = -(L @ (b + 0.5 * h * k2))
            k4 = -(L @ (b + h * k3))
            return b + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        return rk4
    I = sp.identity(L.shape[0], format="csr")
    A, B = (I + 0.5 * h * L).tocsc(), (I - 0.5 * h * L).tocsr()
    if A.shape[0] <= MAX_DIRECT_ROWS:
        try:
            lu = sla.splu(A, permc_spec="COLAMD")
            return lambda b: lu.solve(B @ b)
        except RuntimeError as exc:
            raise SolverError(f"Crank–Nicolson system is singular: {exc}") from exc
    return lambda b: solve(A, B @ b, x0=b)

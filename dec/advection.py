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

Forms of the spatial operator (``form=``; measurements in docs/advection.md, benchmarks/advect_forms.py):

* "advective" (default, 0- and 1-forms): L_X as above. Consistent under refinement on every mesh
  family measured (L2 slope 2.0 regular quad torus, 1.2-1.6 jittered / polygon tori), but not skew in
  the vertex-area inner product on irregular meshes: growing modes (max Re lambda(-L) 0.03-1 on
  jittered / polygon tori, 9.3 for a rotation across a UV sphere's pole fans, where it blows up).
* "split" (0-forms only): :func:`skew_lie_matrix`, M^-1 (K + D), the skew-symmetric split of
  X.grad u = 1/2 [X.grad u + div(X u) - u div X]; constants exact, same mass balance as L_X, energy
  changes only through the discrete divergence D. Where D vanishes (meshes symmetric under the flow,
  the UV sphere's poles) it is exactly energy-conserving and tames the pole-fan blow-up (a full turn
  about x on a 32 x 16 UV sphere: error 0.83, L2 -0.6 %, against x 4e17 for "advective"). On
  jittered and polygon meshes A^T (A = M L_X) is not a consistent adjoint, so the split is
  O(1)-inconsistent (L2 error plateau 0.1-0.2, slope ~0) and D is large: it is worse there, hence not
  the default. Not defined for 1-forms (M1 is singular on quad meshes; the symmetric part of M1 L_X
  is the physical rate-of-strain term for non-Killing flows).

Damping (``hyperviscosity=``, 0-forms; docs/advection.md): L_X's growing modes on irregular meshes
are removed by a hyperviscous step after each explicit (sub-)step of h, (M + h c S_w M^-1 S_w) b' = M b
with
S_w = d0^T diag(l sqrt(|X^flat| / 2)) d0 (~ (|a| h^3 / 2) nabla^4 along the flow; Crank–Nicolson
includes the term in its implicit matrix). Exact: constants unchanged, sum A_v b_v conserved, the
vertex-area norm never increased by it. Default c = HYPERVISCOSITY = 1 for 0-forms (measured: it
bounds every test mesh, e.g. jittered torus error 2.87 -> 0.37, UV-sphere pole crossing 3e21 ->
0.55, and moves the regular torus' period error 0.0848 -> 0.0856); 1-forms are not damped.
"""
import math
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from .hodge import inner_product_matrix
from .operators import DEC
from .solvers import MAX_DIRECT_ROWS, SolverError, solve, square_shift_solver

SCHEMES = ("euler", "rk4", "crank_nicolson")
#: the spatial operator: "advective" L_X itself (spec §5), "split" its skew-symmetrised form (0-forms)
FORMS = ("advective", "split")
#: the default hyperviscous damping of 0-forms (Advector), chosen by measurement (docs/advection.md):
#: 0.3 is the smallest coefficient tried that keeps every test mesh bounded (0.1 lets a rotation
#: across a 64 x 32 UV sphere's poles blow up); 1 leaves a factor 3 of margin for rougher meshes and
#: moves the regular torus' period error by 0.9 % (0.0848 -> 0.0856)
HYPERVISCOSITY = 1.0
#: explicit step limit in CFL steps; Crank–Nicolson is unconditionally stable (no sub-steps)
CFL_FACTOR = {"euler": 0.2, "rk4": 1.0, "crank_nicolson": math.inf}


class AdvectionWarning(UserWarning):
    """dt exceeded the stable explicit step and was split into sub-steps."""


class StepTooLarge(ValueError):
    """The explicit scheme would need more than ``max_substeps`` sub-steps per step: ``substeps``
    (needed), ``cfl`` (the CFL step), ``scheme``, ``dt``."""

    def __init__(self, message, *, dt, cfl, substeps, scheme):
        super().__init__(message)
        self.dt, self.cfl, self.substeps, self.scheme = dt, cfl, substeps, scheme


class AdvectionStates(list):
    """The recorded states (initial first); ``diagnostics[i]`` describes state i, ``times[i]`` its time,
    ``substeps`` the sub-steps per step actually used, ``cfl_step`` the CFL step of the flow,
    ``steps_done`` the steps computed (less than asked when the callback stopped the run; the last
    computed state is then the last one recorded) and ``stopped`` whether the callback stopped it."""

    diagnostics: list
    times: list
    substeps: int
    cfl_step: float
    steps_done: int
    stopped: bool


def cfl_time_step(mesh, X_flat):
    """min over faces of (shortest side of f) / |X^sharp_f|: the time the flow needs to cross a face."""
    u = np.linalg.norm(DEC(mesh).sharp(X_flat), axis=1)
    side = np.empty(mesh.n_faces)
    for g in mesh.groups:
        side[g.faces] = np.linalg.norm(mesh.side_edges(g), axis=2).min(axis=1)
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


def skew_lie_matrix(mesh, X_flat, L=None):
    """The skew-symmetric ("advective/conservative average") split of L_X on 0-forms (spec §5, §6.3):

        L_split = M^-1 (K + D),   A = M L_X,   K = (A - A^T)/2,   D = diag(A^T 1)/2,   M = diag(A_v)

    the discrete form of X.grad u = 1/2 [X.grad u + div(X u) - u div X]. Exactly (to round-off):
    L_split 1 = 0 (A 1 = 0 because d0 1 = 0); 1^T M L_split u = 1^T M L_X u for every u (same mass
    balance as L_X, since 1^T K = -(K 1)^T = (A^T 1)^T / 2); u^T M L_split u = u^T D u, so the
    energy (1/2) u^T M u changes only through the discrete divergence D (K is skew). A^T 1 is the
    weak discrete divergence of X (A^T 1 ~ -M div X): the split is exactly energy-conserving only
    where that vanishes, and it is consistent only where A^T is a consistent discrete adjoint, i.e.
    on regular meshes; see docs/advection.md for where it fails (jittered / polygon meshes).
    ``L`` may pass the already assembled L_X on 0-forms.
    """
    if L is None:
        L = DEC(mesh).lie_matrix(X_flat, 0)
    a = mesh.vertex_areas
    A = (sp.diags(a) @ L).tocsr()
    col = np.asarray(A.sum(axis=0)).ravel()                      # A^T 1
    S = 0.5 * (A - A.T) + sp.diags(0.5 * col)
    return (sp.diags(1.0 / a) @ S).tocsr()


def hyperviscosity_stiffness(mesh, X_flat):
    """S_w = d0^T diag(w) d0 with w_e = l_e sqrt(|X^flat(e)| / 2): the flow-aligned stiffness whose
    square H = M^-1 S_w M^-1 S_w is the hyperviscous damping of :class:`Advector` (0-forms).

    On a grid of spacing h with speed a along an edge, |X^flat| = |a| h and M^-1 S_w ~ -w nabla^2,
    so H ~ w^2 nabla^4 = (|a| h^3 / 2) nabla^4: a mode of wavenumber k is damped at the rate
    ~ |a| h^3 k^4, which is O(|a|/h) at the grid scale (where the growing modes of L_X on irregular
    meshes live, with rates of that order) and O(|a| h^3) on the resolved field. H is a rate (1/time),
    the same for the same flow on a scaled copy of the mesh. M H = S_w M^-1 S_w is symmetric
    positive semi-definite and zero on constants.
    """
    ops = DEC(mesh)
    w = mesh.edge_lengths * np.sqrt(0.5 * np.abs(X_flat))
    return (ops.d0.T @ sp.diags(w) @ ops.d0).tocsr()


def lie_operator(mesh, X_flat, k, form="advective"):
    """The sparse transport operator of ``form`` (FORMS) on k-forms: L_X itself, or for k = 0 its
    split :func:`skew_lie_matrix`. The split is not offered for 1-forms: there the symmetric part of
    M1 L_X is the physical rate-of-strain term, and the 1-form inner product M1 is only positive
    semi-definite on quad meshes (its hourglass kernel), so M1^-1 (skew part) does not exist."""
    if form not in FORMS:
        raise ValueError(f"form must be one of {FORMS}, not {form!r}")
    if form == "split" and int(k) != 0:
        raise ValueError("form='split' is only defined for 0-forms (docs/advection.md); use 'advective'")
    L = DEC(mesh).lie_matrix(X_flat, k)
    return L if form == "advective" else skew_lie_matrix(mesh, X_flat, L)


class Advector:
    """Time stepping of d beta/dt + L beta = 0 for a fixed flow, prepared once (what :func:`advect`
    runs; also usable step by step, e.g. for a modal bake): ``advance(state, n)`` makes n steps of
    ``dt``, each split into ``substeps`` equal sub-steps of ``h`` when dt exceeds the scheme's stable
    explicit step ``limit`` = CFL_FACTOR[scheme] x ``cfl`` (the CFL step of the flow).

    ``L`` is the operator (:func:`lie_operator`), ``flat`` the flow's 1-form. Raises ValueError for bad
    arguments, StepTooLarge when more than ``max_substeps`` sub-steps would be needed, SolverError
    when Crank–Nicolson's matrix cannot be factorised.
    """

    def __init__(self, mesh, X, k, *, dt, scheme="euler", form="advective", hyperviscosity=None,
                 max_substeps=1000):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {SCHEMES}, not {scheme!r}")
        k = int(k)
        if k not in (0, 1):
            raise ValueError(f"advect handles 0-forms and 1-forms, not {k}-forms")
        dt = float(dt)
        if not math.isfinite(dt) or dt < 0:
            raise ValueError("need dt >= 0 (finite)")
        self.hyperviscosity = _hyperviscosity(hyperviscosity, k)
        self.mesh, self.k, self.dt, self.scheme, self.form = mesh, k, dt, scheme, form
        self.flat = DEC(mesh).as_flat(X)
        self.L = lie_operator(mesh, self.flat, k, form)
        self.cfl = cfl_time_step(mesh, self.flat)
        self.limit = CFL_FACTOR[scheme] * self.cfl
        self.substeps = 1 if dt <= self.limit else math.ceil(dt / self.limit)
        if self.substeps > max_substeps:
            raise StepTooLarge(
                f"dt = {dt:g} is {dt / self.cfl:.0f} CFL steps ({self.cfl:.3g}); {scheme} would need "
                f"{self.substeps} sub-steps per step (limit {max_substeps}): use crank_nicolson or a "
                f"smaller dt", dt=dt, cfl=self.cfl, substeps=self.substeps, scheme=scheme)
        self.h = dt / self.substeps
        c = self.hyperviscosity
        if c and scheme == "crank_nicolson":                   # implicit anyway: damp inside the scheme
            S = hyperviscosity_stiffness(mesh, self.flat)
            inv_area = sp.diags(1.0 / mesh.vertex_areas)
            self._step = _stepper((self.L + c * (inv_area @ S @ inv_area @ S)).tocsr(), self.h, scheme)
        elif c:            # each (sub-)step: explicit transport, then the implicit damping step of h
            # (damping per sub-step, not once per dt: growth within dt can exceed what one step
            # damps; measured on a 64 x 32 UV sphere, which blows up with damping once per dt)
            S = hyperviscosity_stiffness(mesh, self.flat)
            area = mesh.vertex_areas
            solve_damping = square_shift_solver(area, S, self.h * c)   # (M + h c S M^-1 S) x = M b
            transport = _stepper(self.L, self.h, scheme)
            self._step = lambda b: _damp_varying(solve_damping, area, transport(b))
        else:
            self._step = _stepper(self.L, self.h, scheme)

    def advance(self, state, steps=1):
        """The state after ``steps`` steps of dt (a new array; ``state`` is not modified)."""
        for _ in range(int(steps) * self.substeps):
            state = self._step(state)
        return state


def advect(mesh, X, beta, k, *, dt, steps, scheme="euler", form="advective", hyperviscosity=None,
           record_every=1, max_substeps=1000, callback=None):
    """Advect the k-form(s) ``beta`` (k = 0: (nV,) or (nV, c) channels, e.g. RGB; k = 1: (nE,) or
    (nE, c)) along X for ``steps`` steps of ``dt`` (module docstring); returns AdvectionStates.

    X: a callable P -> (m, 3), per-vertex (nV, 3) vectors, or its flat 1-form (nE,).
    form: "advective" (L_X, the default for both degrees) or "split" (0-forms: :func:`skew_lie_matrix`).
    hyperviscosity: coefficient c of the hyperviscous damping (0-forms; :class:`Advector`); None: the
    measured default HYPERVISCOSITY for 0-forms, 0 for 1-forms.
    callback(i, steps, state) is called after every step i = 1..steps with the current state (do not
    modify it); returning False stops the run: the states then end with the one of step i (recorded
    even off the ``record_every`` grid) and ``stopped`` is True.
    Raises ValueError for bad arguments (StepTooLarge for a hopeless explicit step) and SolverError
    when Crank–Nicolson's solve fails or a state becomes non-finite.
    """
    k = int(k)
    steps, record_every = int(steps), int(record_every)
    if steps < 0 or record_every < 1:
        raise ValueError("need steps >= 0 and record_every >= 1")
    n = mesh.n_vertices if k == 0 else mesh.n_edges
    state = np.array(beta, dtype=np.float64)
    if k in (0, 1) and (state.shape[:1] != (n,) or not np.isfinite(state).all()):
        raise ValueError(f"a {k}-form needs {n} finite values along its first axis, got shape {state.shape}")
    adv = Advector(mesh, X, k, dt=dt, scheme=scheme, form=form, hyperviscosity=hyperviscosity,
                   max_substeps=max_substeps)
    if adv.substeps > 1:
        warnings.warn(f"dt = {adv.dt:g} exceeds the stable {scheme} step ({adv.limit:.3g} = "
                      f"{CFL_FACTOR[scheme]:g} CFL steps): each step is split into {adv.substeps} sub-steps",
                      AdvectionWarning, stacklevel=2)
    mass = None if k == 0 else inner_product_matrix(mesh, 1)
    out = AdvectionStates([state.copy()])
    out.diagnostics, out.times, out.substeps, out.cfl_step = [diagnostics(mesh, state, k, mass)], [0.0], \
        adv.substeps, adv.cfl
    out.steps_done, out.stopped = 0, False
    for i in range(1, steps + 1):
        state = adv.advance(state)
        if not np.isfinite(state).all():
            raise SolverError(f"step {i}: the advected form became non-finite (dt too large for {scheme})")
        out.steps_done = i
        more = callback(i, steps, state) if callback is not None else None
        out.stopped = more is not None and not more and i < steps
        if i % record_every == 0 or i == steps or out.stopped:
            out.append(state.copy())
            out.diagnostics.append(diagnostics(mesh, state, k, mass))
            out.times.append(i * adv.dt)
        if out.stopped:
            break
    return out


def _hyperviscosity(c, k):
    if c is None:
        return HYPERVISCOSITY if k == 0 else 0.0
    c = float(c)
    if not (math.isfinite(c) and c >= 0):
        raise ValueError(f"hyperviscosity must be a finite number >= 0, got {c}")
    if c and k != 0:
        raise ValueError("hyperviscosity is defined for 0-forms only; use 0 (or None) for vector fields")
    return c


def _damp_varying(solve_damping, area, b):
    """The damping step on the channels of b that vary (a constant channel, e.g. an opaque alpha,
    is left exactly as it is: S_w 1 = 0)."""
    if np.ndim(b) == 1:
        return b if np.ptp(b) == 0 else solve_damping(area * b)
    out = np.array(b)
    vary = np.ptp(b, axis=0) != 0
    if vary.any():
        out[:, vary] = solve_damping(area[:, None] * b[:, vary])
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

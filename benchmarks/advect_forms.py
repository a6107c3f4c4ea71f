"""Advective vs split (skew-symmetrised) transport operator of dec.advect, per scheme: periodicity after
one full period on regular / jittered / polygon tori, the rotated stripe on a UV sphere, the growth
rate of the semi-discrete system, and the consistency of the operators under refinement. Prints the
markdown tables of docs/advection.md.

* Period: X = (-y, x, 0) (period 2 pi), the 0-form cos(u)(1 + z), 200 steps of 2 pi / 200 (explicit
  schemes sub-stepped automatically); error = max|b(2 pi) - b0| / max|b0|, growth = |b(2 pi)|/|b0| - 1
  in the vertex-area L2 norm; max Re lambda(-L) from the dense spectrum (e^(2 pi rate) is the growth of
  the worst mode over the period, whatever the time scheme).
* Stripe: UV sphere 2n x n, exp(-(x/0.35)^2) rotated a quarter turn about z (100 RK4 steps), max error
  against the exactly rotated stripe; also rotation about x (through the poles' fans), one full period.
* Consistency: max / L2 error of L u against X.grad u = -sin(u)(1 + z) for u = cos(u)(1 + z),
  N = 12, 24, 48 (2N x N tori), slope of log err vs log N (L2 norm).
* 1-forms: the talk's torus experiment (Y0 = ((1 + cos(u)/2) Y)^flat, 300 RK4 steps); the split is
  undefined there: the smallest eigenvalue of the 1-form inner product M1 is reported.

Run from the repository root:  .venv/bin/python benchmarks/advect_forms.py   (about a minute)
"""
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).absolute().parent.parent))
import dec  # noqa: E402
from dec import primitives as P  # noqa: E402
from dec.advection import FORMS, SCHEMES, AdvectionWarning, Advector, advect  # noqa: E402
from dec.validation import torus_Y  # noqa: E402


def rotation(p):
    return np.stack([-p[:, 1], p[:, 0], 0 * p[:, 0]], axis=1)


def rotation_x(p):
    return np.stack([0 * p[:, 0], -p[:, 2], p[:, 1]], axis=1)


def _u(p):
    return np.arctan2(p[:, 1], p[:, 0])


def l2(m, b):
    return float(np.sqrt(m.vertex_areas @ (b * b)))


TORI = {
    "quad torus 48×24": lambda: P.torus(48, 24),
    "quad torus 48×24, jitter 0.05": lambda: P.torus(48, 24, jitter=0.05, seed=1),
    "quad torus 48×24, jitter 0.2": lambda: P.torus(48, 24, jitter=0.2, seed=1),
    "polygon torus 48×24 (hex/tri/quad)": lambda: P.polygon_torus(48, 24),
    "polygon torus 48×24, jitter 0.05": lambda: P.polygon_torus(48, 24, jitter=0.05, seed=1),
    "polygon torus 48×24, jitter 0.1": lambda: P.polygon_torus(48, 24, jitter=0.1, seed=1),
    "polygon torus 24×12, jitter 0.05": lambda: P.polygon_torus(24, 12, jitter=0.05, seed=1),
    "polygon torus 48×24, jitter 0.2": lambda: P.polygon_torus(48, 24, jitter=0.2, seed=1),
}


def max_growth_rate(L):
    return float(np.linalg.eigvals(-L.toarray()).real.max())


def period_table():
    rows = ["| mesh | form | scheme | sub-steps | error | L2 growth | max Re λ(−L) |", "|---|---|---|---:|---:|---:|---:|"]
    for name, make in TORI.items():
        m = make()
        b0 = np.cos(_u(m.vertices)) * (1 + m.vertices[:, 2])
        for form in FORMS:
            rate = max_growth_rate(Advector(m, rotation, 0, dt=0.1, form=form).L)
            for scheme in SCHEMES:
                with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
                    warnings.simplefilter("ignore", AdvectionWarning)
                    try:
                        st = advect(m, rotation, b0, 0, dt=2 * np.pi / 200, steps=200, scheme=scheme, form=form,
                                    record_every=200, hyperviscosity=0)
                        b, sub = st[-1], st.substeps
                        err = f"{np.abs(b - b0).max() / np.abs(b0).max():.3g}"
                        growth = f"{l2(m, b) / l2(m, b0) - 1:+.2e}"
                    except dec.SolverError:
                        sub, err, growth = "", "blew up", "∞"
                rows.append(f"| {name} | {form} | {scheme} | {sub} | {err} | {growth} | {rate:.2g} |")
            print(rows[-1], file=sys.stderr, flush=True)
    return rows


def stripe_table():
    rows = ["| UV sphere | form | quarter turn about z: max error | full turn about x: error | L2 growth | max Re λ(−L), about x |",
            "|---|---|---:|---:|---:|---:|"]
    stripe = lambda p: np.exp(-(p[:, 0] / 0.35) ** 2)
    for n in (16, 32, 64):
        m = P.uv_sphere(2 * n, n)
        c, s = np.cos(-np.pi / 2), np.sin(-np.pi / 2)
        back = m.vertices @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        b0x = m.vertices[:, 2] + np.cos(3 * _u(m.vertices)) * (1 - m.vertices[:, 2] ** 2)
        for form in FORMS:
            st = advect(m, rotation, stripe(m.vertices), 0, dt=np.pi / 200, steps=100, scheme="rk4", form=form,
                        record_every=100, hyperviscosity=0)
            ez = np.abs(st[-1] - stripe(back)).max()
            with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
                warnings.simplefilter("ignore", AdvectionWarning)
                try:
                    sx = advect(m, rotation_x, b0x, 0, dt=2 * np.pi / 400, steps=400, scheme="rk4", form=form,
                                record_every=400, hyperviscosity=0)
                    ex = f"{np.abs(sx[-1] - b0x).max() / np.abs(b0x).max():.3g}"
                    gx = f"{l2(m, sx[-1]) / l2(m, b0x) - 1:+.2e}"
                except dec.SolverError:
                    ex, gx = "blew up", "∞"
            rate = max_growth_rate(Advector(m, rotation_x, 0, dt=0.1, form=form).L) if m.n_vertices < 1200 else float("nan")
            rows.append(f"| {2 * n}×{n} | {form} | {ez:.3g} | {ex} | {gx} | {rate:.2g} |")
            print(rows[-1], file=sys.stderr, flush=True)
    return rows


def consistency_table():
    families = {"quad torus": lambda N: P.torus(2 * N, N),
                "quad torus, jitter 0.2": lambda N: P.torus(2 * N, N, jitter=0.2, seed=1),
                "polygon torus": lambda N: P.polygon_torus(2 * N, N),
                "polygon torus, jitter 0.05": lambda N: P.polygon_torus(2 * N, N, jitter=0.05, seed=1),
                "polygon torus, jitter 0.2": lambda N: P.polygon_torus(2 * N, N, jitter=0.2, seed=1)}
    Ns = (12, 24, 48)
    rows = ["| mesh | form | " + " | ".join(f"N = {N}: max / L2" for N in Ns) + " | slope (L2) |",
            "|---|---|" + "---:|" * (len(Ns) + 1)]
    for name, make in families.items():
        errs = {f: [] for f in FORMS}
        for N in Ns:
            m = make(N)
            p = m.vertices
            f0, exact = np.cos(_u(p)) * (1 + p[:, 2]), -np.sin(_u(p)) * (1 + p[:, 2])
            for form in FORMS:
                e = Advector(m, rotation, 0, dt=0.1, form=form).L @ f0 - exact
                errs[form].append((np.abs(e).max(), math.sqrt(m.vertex_areas @ e ** 2 / m.vertex_areas.sum())))
        for form in FORMS:
            e2 = np.array([x[1] for x in errs[form]])
            slope = -np.polyfit(np.log(Ns), np.log(e2), 1)[0]
            rows.append(f"| {name} | {form} | " + " | ".join(f"{a:.2g} / {b:.2g}" for a, b in errs[form])
                        + f" | {slope:.2f} |")
    return rows


def one_form_table():
    rows = ["| torus | scheme | error | L2 growth | min eigenvalue of M1 |", "|---|---|---:|---:|---:|"]
    for name, make in (("quad 48×24", lambda: P.torus(48, 24)),
                       ("quad 48×24, jitter 0.05", lambda: P.torus(48, 24, jitter=0.05, seed=1)),
                       ("polygon 48×24, jitter 0.05", lambda: P.polygon_torus(48, 24, jitter=0.05, seed=1))):
        m = make()
        ops = dec.DEC(m)
        Y0 = ops.flat(lambda p: (1 + 0.5 * np.cos(_u(p)))[:, None] * torus_Y(p))
        M1 = ops.inner_product(1)
        lam = np.linalg.eigvalsh(M1.toarray()).min()
        for scheme in ("rk4", "crank_nicolson"):
            with np.errstate(over="ignore", invalid="ignore"):
                try:
                    st = advect(m, rotation, Y0, 1, dt=2 * np.pi / 300, steps=300, scheme=scheme, record_every=300)
                    err = f"{np.abs(st[-1] - Y0).max() / np.abs(Y0).max():.3g}"
                    g = f"{st.diagnostics[-1]['l2'][0] / st.diagnostics[0]['l2'][0] - 1:+.2e}"
                except dec.SolverError:
                    err, g = "blew up", "∞"
            rows.append(f"| {name} | {scheme} | {err} | {g} | {lam:.1e} |")
    return rows


DAMPING_MESHES = dict(list(TORI.items())[:6] + [
    ("UV sphere 32×16, about x", lambda: P.uv_sphere(32, 16)),
    ("UV sphere 64×32, about x", lambda: P.uv_sphere(64, 32)),
])


def _upwind_rk4(m, flow, b0, c, steps=200):
    """For comparison only: RK4 on L_X + c M^-1 d0^T diag(|X^flat|/2) d0 (first-order upwind diffusion)."""
    import scipy.sparse as sp
    from dec.advection import _stepper
    ops = dec.DEC(m)
    Xf = ops.as_flat(flow)
    L = (ops.lie_matrix(Xf, 0) + c * sp.diags(1 / m.vertex_areas) @ ops.d0.T @ sp.diags(0.5 * np.abs(Xf)) @ ops.d0).tocsr()
    n = steps * max(1, int(np.ceil(2 * np.pi / steps / dec.advection.cfl_time_step(m, Xf))))
    step, b = _stepper(L, 2 * np.pi / n, "rk4"), b0.copy()
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(n):
            b = step(b)
    return b, max_growth_rate(L)


def damping_table():
    """One period with the hyperviscous damping of dec.advect (RK4 transport + implicit damping, the
    default c = HYPERVISCOSITY), against no damping and first-order upwind diffusion."""
    cs = (0.0, 0.1, 0.3, 1.0, 3.0)
    ups = (0.25, 0.5)
    rows = ["| mesh | " + " | ".join(f"hyperviscosity {c:g}" for c in cs) + " | "
            + " | ".join(f"upwind {c:g}" for c in ups) + " |", "|---|" + "---:|" * (len(cs) + len(ups))]
    for name, make in DAMPING_MESHES.items():
        m = make()
        if name.startswith("UV"):
            flow, b0 = rotation_x, np.exp(-((m.vertices[:, 1] - 0.5) / 0.35) ** 2)
        else:
            flow, b0 = rotation, np.cos(_u(m.vertices)) * (1 + m.vertices[:, 2])
        cells = []
        for c in cs:
            with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
                warnings.simplefilter("ignore", AdvectionWarning)
                try:
                    b = advect(m, flow, b0, 0, dt=2 * np.pi / 200, steps=200, scheme="rk4", record_every=200,
                               hyperviscosity=c)[-1]
                    cells.append(f"{np.abs(b - b0).max() / np.abs(b0).max():.3g} / {l2(m, b) / l2(m, b0) - 1:+.1e}")
                except dec.SolverError:
                    cells.append("blew up")
        for c in ups:
            b, rate = _upwind_rk4(m, flow, b0, c)
            ok = np.isfinite(b).all()
            cells.append(f"{np.abs(b - b0).max() / np.abs(b0).max():.3g} / {l2(m, b) / l2(m, b0) - 1:+.1e}"
                         if ok else "blew up")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
        print(rows[-1], file=sys.stderr, flush=True)
    return rows


if __name__ == "__main__":
    t0 = time.perf_counter()
    only = sys.argv[1:]
    for title, table in (("Period", period_table), ("Stripe", stripe_table), ("Consistency", consistency_table),
                         ("1-forms", one_form_table), ("Damping", damping_table)):
        if only and title not in only:
            continue
        print(f"\n### {title}\n")
        print("\n".join(table()), flush=True)
    print(f"\n({time.perf_counter() - t0:.0f} s)")

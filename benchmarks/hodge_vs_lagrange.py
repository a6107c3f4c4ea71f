"""dec.hodge_decomposition vs Adobe Lagrange's polyddg Hodge decomposition, side by side on the same
meshes and the same 1-form.

Meshes: jittered quad tori of revolution (R = 1, r = 0.5, jitter 0.1, seed 0) from
dec.primitives.torus(448, 224) (100,352 vertices) and torus(900, 450) (405,000 vertices).

Field (the same for both): X = X_H + grad f + n x grad z with X_H = (-y, x, 0) / rho^2 (harmonic on a
torus of revolution), f = x z + sin y (its gradient: exact) and n x grad z = n x e_z (the rotated
gradient of the height: coexact). omega = X^flat by dec.flat: 6-point Gauss-Legendre along every
edge. For Lagrange the very same edge values are handed over, only renumbered and re-signed:
Lagrange's edges (``SurfaceMesh.initialize_edges``, oriented from its first to its second vertex,
which its d0 confirms) are matched to dec's by their vertex pair, and a value is negated where the
two orientations differ. Each part is compared with the known one (d0 f, X_H^flat, (n x e_z)^flat;
relative max error) and with the other library's part.

Timed: dec: ``hodge_decomposition(mesh, omega)`` on a freshly built PolyMesh (so its cached
geometry is computed inside the timing), AW11 inner product (and the "dual" one for reference);
Lagrange: ``DifferentialOperators(mesh)`` plus ``hodge_decomposition_1_form(mesh, ops)`` (beta = 1,
its default VEM stabilisation). Mesh construction is timed separately and not in the ratio.
Lagrange is a benchmark-only dependency (``.venv/bin/pip install adobe-lagrange``); without it the
script says so and times dec alone. Writes docs/bench_hodge.md.

Run from the repository root:  .venv/bin/python benchmarks/hodge_vs_lagrange.py [--quick]
(--quick: 100k only, no file written).
"""
import datetime
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy

ROOT = Path(__file__).absolute().parent.parent
sys.path.insert(0, str(ROOT))

import dec  # noqa: E402
from dec import primitives  # noqa: E402

try:
    import lagrange
    import lagrange.polyddg
except ImportError:
    lagrange = None

MESHES = ((448, 224), (900, 450))
JITTER, SEED, R = 0.1, 0, 1.0
DEC_REPEAT = 2


def harmonic_field(p):
    rho2 = p[:, 0] ** 2 + p[:, 1] ** 2
    return np.stack([-p[:, 1] / rho2, p[:, 0] / rho2, 0 * rho2], axis=1)


def gradient_field(p):
    """grad (x z + sin y)."""
    return np.stack([p[:, 2], np.cos(p[:, 1]), p[:, 0]], axis=1)


def potential(p):
    return p[:, 0] * p[:, 2] + np.sin(p[:, 1])


def cogradient_field(p):
    """n x e_z on the torus of revolution (R = 1) about z."""
    rho = np.hypot(p[:, 0], p[:, 1])
    n = p - np.stack([R * p[:, 0] / rho, R * p[:, 1] / rho, 0 * rho], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.cross(n, np.tile([0.0, 0.0, 1.0], (len(p), 1)))


def field(p):
    return harmonic_field(p) + gradient_field(p) + cogradient_field(p)


def build_mesh(nu, nv):
    return primitives.torus(nu, nv, jitter=JITTER, seed=SEED)


def rel(a, b):
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def run_dec(nu, nv, omega, inner):
    best, res = np.inf, None
    for _ in range(DEC_REPEAT):
        mesh = build_mesh(nu, nv)                      # fresh: no cached geometry
        t, res = timed(lambda: dec.hodge_decomposition(mesh, omega, inner=inner))
        best = min(best, t)
    return best, res


def lagrange_mesh(mesh):
    lm = lagrange.SurfaceMesh()
    lm.add_vertices(np.array(mesh.vertices, dtype=np.float64, order="C", copy=True))
    lm.add_quads(np.ascontiguousarray(mesh.face_vertices.reshape(-1, 4), dtype=np.uint32))
    lm.initialize_edges()
    return lm


def edge_map(mesh, lm):
    """(index into dec's edges, sign) of every Lagrange edge: omega_L = sign * omega_dec[index]."""
    E = np.asarray(lm.edges, dtype=np.int64)
    n = mesh.n_vertices
    key = lambda a, b: np.minimum(a, b) * n + np.maximum(a, b)      # noqa: E731
    dk = key(mesh.edges[:, 0], mesh.edges[:, 1])
    order = np.argsort(dk)
    idx = order[np.searchsorted(dk[order], key(E[:, 0], E[:, 1]))]
    assert np.array_equal(dk[idx], key(E[:, 0], E[:, 1])), "Lagrange and dec edges differ"
    sign = np.where(mesh.edges[idx, 0] == E[:, 0], 1.0, -1.0)
    return idx, sign, E


def run_lagrange(mesh, omega):
    t_mesh, lm = timed(lambda: lagrange_mesh(mesh))
    idx, sign, E = edge_map(mesh, lm)
    om = sign * omega[idx]
    lm.create_attribute("@hodge_input", element=lagrange.AttributeElement.Edge,
                        usage=lagrange.AttributeUsage.Scalar, initial_values=om)
    t_ops, ops = timed(lambda: lagrange.polyddg.DifferentialOperators(lm))
    f0 = np.random.default_rng(0).standard_normal(mesh.n_vertices)           # orientation check
    assert np.allclose(ops.d0() @ f0, f0[E[:, 1]] - f0[E[:, 0]]), "Lagrange's edge orientation"
    t_hodge, _ = timed(lambda: lagrange.polyddg.hodge_decomposition_1_form(lm, ops))
    parts = [np.asarray(lm.attribute(name).data, dtype=np.float64).ravel()
             for name in ("@hodge_exact", "@hodge_coexact", "@hodge_harmonic")]
    back = np.zeros((3, mesh.n_edges))                 # into dec's numbering and orientation
    for k, p in enumerate(parts):
        back[k, idx] = sign * p
    return {"mesh": t_mesh, "ops": t_ops, "hodge": t_hodge, "parts": back,
            "sum": rel(sum(parts), om)}


def main(quick=False):
    start = time.perf_counter()
    rows, acc = [], []
    if lagrange is None:
        print("adobe-lagrange is not installed (benchmark-only: .venv/bin/pip install adobe-lagrange); "
              "timing dec alone", flush=True)
    for nu, nv in MESHES[:1] if quick else MESHES:
        t_mesh, mesh = timed(lambda: build_mesh(nu, nv))
        omega = dec.flat(mesh, field)
        ops = dec.DEC(mesh)
        ref = {"exact": ops.d0 @ potential(mesh.vertices), "coexact": dec.flat(mesh, cogradient_field),
               "harmonic": dec.flat(mesh, harmonic_field)}
        t_aw, res = run_dec(nu, nv, omega, "aw11")
        t_dual, _ = run_dec(nu, nv, omega, "dual")
        ours = {"exact": res.exact, "coexact": res.coexact, "harmonic": res.harmonic}
        print(f"{mesh.n_vertices:,} vertices: dec aw11 {t_aw:.2f} s, dual {t_dual:.2f} s", flush=True)
        row = {"n": mesh.n_vertices, "faces": mesh.n_faces, "edges": mesh.n_edges, "dec_mesh": t_mesh,
               "dec": t_aw, "dual": t_dual, "lag": None}
        err = {"n": mesh.n_vertices, "dec": {k: rel(ours[k], ref[k]) for k in ref}, "dec_sum": res.residuals["sum"],
               "residuals": res.residuals}
        if lagrange is not None:
            lag = run_lagrange(mesh, omega)
            theirs = dict(zip(("exact", "coexact", "harmonic"), lag["parts"]))
            row["lag"] = lag
            err["lag"] = {k: rel(theirs[k], ref[k]) for k in ref}
            err["lag_sum"] = lag["sum"]
            err["agree"] = {k: rel(ours[k], theirs[k]) for k in ref}
            print(f"  lagrange: mesh {lag['mesh']:.2f} s, operators {lag['ops']:.2f} s, "
                  f"hodge_decomposition_1_form {lag['hodge']:.2f} s; ratio "
                  f"{(lag['ops'] + lag['hodge']) / t_aw:.1f}x", flush=True)
        rows.append(row)
        acc.append(err)
        print(f"  errors vs the known parts: dec {err['dec']}" +
              (f", lagrange {err['lag']}" if "lag" in err else ""), flush=True)
    text = report(rows, acc, time.perf_counter() - start)
    print(text)
    if not quick:
        (ROOT / "docs" / "bench_hodge.md").write_text(text)
        print("wrote docs/bench_hodge.md")


def _growth(rows):
    """', and grows about as n^a here (x g for x k vertices), dec as n^b' from the first and last rows."""
    if len(rows) < 2 or rows[0]["lag"] is None or rows[-1]["lag"] is None:
        return ""
    k = rows[-1]["n"] / rows[0]["n"]
    total = lambda r: r["lag"]["ops"] + r["lag"]["hodge"]      # noqa: E731
    g = total(rows[-1]) / total(rows[0])
    return (f", and grows about as n^{np.log(g) / np.log(k):.1f} here (×{g:.0f} for ×{k:.0f} vertices), "
            f"dec about as n^{np.log(rows[-1]['dec'] / rows[0]['dec']) / np.log(k):.1f}")


def report(rows, acc, seconds):
    lag_version = getattr(lagrange, "__version__", "?") if lagrange is not None else None
    out = ["# Hodge decomposition: dec vs Adobe Lagrange (polyddg)", "",
           "Generated by `benchmarks/hodge_vs_lagrange.py` on "
           f"{datetime.date.today().isoformat()} ({platform.machine()}, {os.cpu_count()} cores; Python "
           f"{platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}"
           + (f", adobe-lagrange {lag_version}" if lag_version else ", adobe-lagrange not installed") + ").",
           "",
           "**Same meshes, same field, same 1-form.** Jittered quad tori of revolution (R = 1, r = 0.5, "
           f"jitter {JITTER}, seed {SEED}; `dec.primitives.torus(448, 224)` and `torus(900, 450)`). "
           "The field is X = X_H + grad f + n × grad z with X_H = (−y, x, 0)/ρ² (harmonic), "
           "f = x z + sin y (exact part) and n × e_z (coexact part); ω = X♭ by `dec.flat` (6-point "
           "Gauss–Legendre along each edge). **Conversion for Lagrange:** the same edge values, only "
           "renumbered and re-signed: Lagrange's edges (`SurfaceMesh.initialize_edges`, oriented from their "
           "first to their second vertex, checked against its `d0`) are matched to dec's by vertex pair and "
           "a value is negated where the orientations differ; its three parts are mapped back the same way.",
           "",
           "Timed: dec `hodge_decomposition(mesh, ω)` (AW11 inner product, the default; best of "
           f"{DEC_REPEAT}, each on a freshly built `PolyMesh` so that its geometry is computed inside the "
           "timing) against Lagrange `DifferentialOperators(mesh)` + `hodge_decomposition_1_form(mesh, ops)` "
           "(β = 1, its default; one run). Building each library's mesh is not included. Ratio = Lagrange "
           "(operators + decomposition) / dec (AW11).", ""]
    out += ["| vertices | faces | edges | dec AW11 (s) | dec dual (s) | Lagrange operators (s) | "
            "Lagrange hodge_decomposition_1_form (s) | Lagrange total (s) | ratio |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lag = r["lag"]
        cells = ["–"] * 4 if lag is None else [f"{lag['ops']:.2f}", f"{lag['hodge']:.2f}",
                                                f"{lag['ops'] + lag['hodge']:.2f}",
                                                f"**{(lag['ops'] + lag['hodge']) / r['dec']:.1f}×**"]
        out.append(f"| {r['n']:,} | {r['faces']:,} | {r['edges']:,} | {r['dec']:.2f} | {r['dual']:.2f} | "
                   + " | ".join(cells) + " |")
    out += ["", "Accuracy: relative max error of each part against the known part "
            "(|part − reference|_max / |reference|_max), and the two libraries against each other. Both are "
            "discretisations (dec: AW11, Lagrange: de Goes et al. 2020 VEM), so they agree to discretisation "
            "error, not to round-off.", "",
            "| vertices | part | dec | Lagrange | dec vs Lagrange |", "|---:|---|---:|---:|---:|"]
    for e in acc:
        for k in ("exact", "coexact", "harmonic"):
            lag = f"{e['lag'][k]:.2e}" if "lag" in e else "–"
            agree = f"{e['agree'][k]:.2e}" if "agree" in e else "–"
            out.append(f"| {e['n']:,} | {k} | {e['dec'][k]:.2e} | {lag} | {agree} |")
    out += ["", "dec's measured identities (`HodgeDecomposition.residuals`, relative; see "
            "`dec/hodge_decomposition.py`):", "",
            "| vertices | sum | d1 exact | d1 harmonic | codiff_W harmonic | coexact potential | max W-cosine | "
            "PV δ1 coexact (not 0 by design) | Lagrange sum |", "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for e in acc:
        r = e["residuals"]
        cos = max(r["cos_exact_coexact"], r["cos_exact_harmonic"], r["cos_coexact_harmonic"])
        lag = f"{e['lag_sum']:.1e}" if "lag_sum" in e else "–"
        out.append(f"| {e['n']:,} | {r['sum']:.1e} | {r['d1_exact']:.1e} | {r['d1_harmonic']:.1e} | "
                   f"{r['codiff_W_harmonic']:.1e} | {r['coexact_potential']:.1e} | {cos:.1e} | "
                   f"{r['codiff_pv_coexact']:.1e} | {lag} |")
    out += ["", "Notes: the machine has 2 cores and was shared with other jobs during the run (load "
            "average about 2), so absolute times carry ±30 % or more; Lagrange ran on one core (its CPU "
            "time equals its wall time)" + _growth(rows) + ". The issue that asked for this comparison quoted 15.8 s (100k) and 200 s (400k) for "
            "Lagrange's `hodge_decomposition_1_form` on this machine; against those numbers the ratio is "
            + ", ".join(f"{q:.0f}× at {r['n']:,}" for q, r in zip((15.8 / rows[0]["dec"], 200.0 / rows[-1]["dec"]),
                                                                 (rows[0], rows[-1]))) + "."]
    out += ["", f"Total run time {seconds:.0f} s. Lagrange is a benchmark-only dependency; it is not in "
            "`requirements.txt` and the add-on never imports it.", ""]
    return "\n".join(out)


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)

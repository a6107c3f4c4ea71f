"""Lie advection (dec.advect): periodicity on the torus, rotation on the sphere, schemes, CFL guard."""
import warnings

import numpy as np
import pytest

import dec
from dec import primitives as P
from dec.advection import AdvectionWarning, Advector, StepTooLarge, advect, lie_operator, skew_lie_matrix
from dec.validation import torus_Y


def rotation(p):
    return np.stack([-p[:, 1], p[:, 0], 0 * p[:, 0]], axis=1)


def _u(p):
    return np.arctan2(p[:, 1], p[:, 0])


def _period(N, scheme, steps=200, max_substeps=1000, hyperviscosity=0.0):
    """One period on the 2N x N torus; the time schemes are compared on the paper's operator."""
    m = P.torus(2 * N, N)
    b0 = np.cos(_u(m.vertices)) * (1 + m.vertices[:, 2])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AdvectionWarning)
        st = advect(m, rotation, b0, 0, dt=2 * np.pi / steps, steps=steps, scheme=scheme,
                    record_every=steps, max_substeps=max_substeps, hyperviscosity=hyperviscosity)
    return st, b0


def test_full_period_returns_and_stable_schemes_beat_euler():
    errs = {}
    for scheme in ("euler", "rk4", "crank_nicolson"):
        st, b0 = _period(24, scheme)
        errs[scheme] = np.abs(st[-1] - b0).max() / np.abs(b0).max()
        drift = st.diagnostics[-1]["l2"][0] / st.diagnostics[0]["l2"][0] - 1
        errs[scheme + " drift"] = abs(drift)
    assert errs["rk4"] < errs["euler"] and errs["crank_nicolson"] < errs["euler"]
    assert errs["rk4 drift"] < 0.1 * errs["euler drift"]
    assert errs["rk4"] < 0.3


def test_period_error_decreases_under_refinement():
    e = [np.abs(st[-1] - b0).max() / np.abs(b0).max() for st, b0 in (_period(N, "rk4") for N in (12, 24, 48))]
    assert e[0] > e[1] > e[2], e
    assert e[2] < 0.25 * e[0]


def test_stripe_on_sphere_lands_where_the_rotation_puts_it():
    errs = []
    for n in (16, 32, 64):
        m = P.uv_sphere(2 * n, n)
        stripe = lambda p: np.exp(-(p[:, 0] / 0.35) ** 2)
        quarter = np.pi / 2
        st = advect(m, rotation, stripe(m.vertices), 0, dt=quarter / 100, steps=100, scheme="rk4", record_every=100)
        c, s = np.cos(-quarter), np.sin(-quarter)
        back = m.vertices @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])      # R(-t) p
        errs.append(np.abs(st[-1] - stripe(back)).max())
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[-1] < 0.2                 # 0.146 at 128 x 64: a sharp stripe (width 0.35) after a quarter turn


def test_vector_field_returns_after_one_period():
    errs = []
    for N in (12, 24):
        m = P.torus(2 * N, N)
        ops = dec.DEC(m)
        Y0 = ops.flat(lambda p: (1 + 0.5 * np.cos(_u(p)))[:, None] * torus_Y(p))
        st = advect(m, rotation, Y0, 1, dt=2 * np.pi / 300, steps=300, scheme="rk4", record_every=300)
        errs.append(np.abs(st[-1] - Y0).max() / np.abs(Y0).max())
    assert errs[1] < errs[0] and errs[1] < 0.1, errs


def test_rgb_channels_and_conservation():
    m = P.torus(24, 12)
    rgb = np.stack([np.cos(_u(m.vertices)), m.vertices[:, 2], np.ones(m.n_vertices)], axis=1)
    st = advect(m, rotation, rgb, 0, dt=0.02, steps=20, scheme="rk4", record_every=10)
    assert len(st) == 3 and st.times == [0.0, 0.2, 0.4]
    single = advect(m, rotation, rgb[:, 1], 0, dt=0.02, steps=20, scheme="rk4", record_every=20)
    np.testing.assert_allclose(st[-1][:, 1], single[-1], atol=1e-13)
    np.testing.assert_allclose(st[-1][:, 2], 1.0, atol=1e-12)                # constants stay constant
    integral = np.array([d["integral"][1] for d in st.diagnostics])
    assert np.abs(integral - integral[0]).max() < 1e-3 * np.abs(st.diagnostics[0]["l2"][1])


def test_cfl_guard_substeps_and_refuses_hopeless_steps():
    m = P.torus(24, 12)
    b0 = np.cos(_u(m.vertices))
    with pytest.warns(AdvectionWarning, match="sub-steps"):
        st = advect(m, rotation, b0, 0, dt=1.0, steps=2, scheme="rk4")
    assert st.substeps > 1 and np.isfinite(st[-1]).all()
    with pytest.raises(ValueError, match="crank_nicolson"):
        advect(m, rotation, b0, 0, dt=100.0, steps=1, scheme="euler", max_substeps=10)
    st = advect(m, rotation, b0, 0, dt=1.0, steps=2, scheme="crank_nicolson")      # A-stable: no sub-steps
    assert st.substeps == 1 and np.abs(st[-1]).max() < 2 * np.abs(b0).max()
    with pytest.raises(ValueError):
        advect(m, rotation, b0[:-1], 0, dt=0.1, steps=1)


# ------------------------------------------------------------------ the split (skew-symmetrised) operator

def _split_and_L(m, X=rotation):
    ops = dec.DEC(m)
    Xf = ops.as_flat(X)
    return skew_lie_matrix(m, Xf), ops.lie_matrix(Xf, 0)


@pytest.mark.parametrize("make", [lambda: P.polygon_torus(24, 12, jitter=0.2, seed=2),
                                  lambda: P.uv_sphere(16, 8), lambda: P.hexquad(8, jitter=0.2)],
                         ids=["polygon torus", "uv sphere", "planar hexquad"])
def test_split_identities(make):
    m = make()
    flow = lambda p: np.stack([-p[:, 1] + 0.3 * p[:, 2], p[:, 0], 0.2 + 0 * p[:, 0]], axis=1)   # not Killing
    S, L = _split_and_L(m, flow)
    a = m.vertex_areas
    u = np.random.default_rng(1).standard_normal((m.n_vertices, 4))
    scale = np.abs(a[:, None] * (L @ u)).sum()
    np.testing.assert_allclose(S @ np.ones(m.n_vertices), 0, atol=1e-12 * np.abs(L).max())   # constants
    np.testing.assert_allclose(a @ (S @ u), a @ (L @ u), atol=1e-12 * scale)                    # mass balance
    A = a[:, None] * L.toarray()
    D = 0.5 * A.sum(axis=0)
    assert np.abs(D).max() > 1e-6 * np.abs(A).max()            # a real divergence term, so the test bites
    energy = np.einsum("vc,vc->c", a[:, None] * (S @ u), u)
    np.testing.assert_allclose(energy, np.einsum("v,vc->c", D, u * u), atol=1e-12 * scale)     # u^T M S u = u^T D u
    K = a[:, None] * S.toarray() - np.diag(D)
    np.testing.assert_allclose(K, -K.T, atol=1e-13 * np.abs(A).max())


def _consistency(make, form):
    e = []
    for N in (12, 24, 48):
        m = make(N)
        p = m.vertices
        f, exact = np.cos(_u(p)) * (1 + p[:, 2]), -np.sin(_u(p)) * (1 + p[:, 2])      # X.grad f = df/du
        err = lie_operator(m, dec.DEC(m).as_flat(rotation), 0, form) @ f - exact
        e.append(np.sqrt(m.vertex_areas @ err ** 2 / m.vertex_areas.sum()))
    return -np.polyfit(np.log([12, 24, 48]), np.log(e), 1)[0], e


def test_consistency_slopes():
    slope, e = _consistency(lambda N: P.torus(2 * N, N), "split")
    assert slope > 1.8, e                                   # 1.98 measured (regular quad torus)
    slope, e = _consistency(lambda N: P.polygon_torus(2 * N, N, jitter=0.2, seed=1), "advective")
    assert slope > 1.0, e                                   # 1.26 measured
    slope, e = _consistency(lambda N: P.polygon_torus(2 * N, N, jitter=0.2, seed=1), "split")
    assert slope < 0.3 and e[-1] > 0.1, e                   # the split's plateau (docs/advection.md): 0.18 at N = 48


def _polygon_period(scheme, form="advective", hyperviscosity=0.0, jitter=0.05):
    m = P.polygon_torus(48, 24, jitter=jitter, seed=1)
    b0 = np.cos(_u(m.vertices)) * (1 + m.vertices[:, 2])
    with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", AdvectionWarning)
        st = advect(m, rotation, b0, 0, dt=2 * np.pi / 200, steps=200, scheme=scheme, form=form,
                    record_every=200, hyperviscosity=hyperviscosity)
    err = np.abs(st[-1] - b0).max() / np.abs(b0).max()
    return err, st.diagnostics[-1]["l2"][0] / st.diagnostics[0]["l2"][0] - 1


def test_jittered_polygon_torus_period():
    """hexagons, triangles and quads, jittered: the paper's (advective) operator, one period."""
    err = {s: _polygon_period(s) for s in ("euler", "rk4", "crank_nicolson")}
    for s in ("rk4", "crank_nicolson"):
        assert err[s][0] < 0.2 and err[s][0] < err["euler"][0], err       # 0.185 / 0.186 vs 0.217 measured
        assert abs(err[s][1]) < 0.01 < err["euler"][1], err               # -2.1e-3 vs +4.7e-2
    split_err, _ = _polygon_period("rk4", "split")
    assert split_err > 5 * err["rk4"][0]                                  # 14.1: why split is not the default


def test_split_tames_the_uv_sphere_poles():
    m = P.uv_sphere(32, 16)
    b0 = m.vertices[:, 2] + np.cos(3 * _u(m.vertices)) * (1 - m.vertices[:, 2] ** 2)
    flow = lambda p: np.stack([0 * p[:, 0], -p[:, 2], p[:, 1]], axis=1)          # rotation about x
    st = advect(m, flow, b0, 0, dt=2 * np.pi / 400, steps=400, scheme="rk4", form="split", record_every=400,
                hyperviscosity=0)
    growth = st.diagnostics[-1]["l2"][0] / st.diagnostics[0]["l2"][0] - 1
    assert np.abs(st[-1] - b0).max() / np.abs(b0).max() < 1.0 and abs(growth) < 0.02      # 0.83, -6.5e-3
    with np.errstate(over="ignore", invalid="ignore"):
        adv = advect(m, flow, b0, 0, dt=2 * np.pi / 400, steps=400, scheme="rk4", record_every=400,
                     hyperviscosity=0)
    assert adv.diagnostics[-1]["l2"][0] > 1e3 * adv.diagnostics[0]["l2"][0]     # advective: x 4e17 (pole fans)


def test_split_is_zero_forms_only_and_forms_are_checked():
    m = P.torus(12, 6)
    with pytest.raises(ValueError, match="0-forms"):
        advect(m, rotation, np.zeros(m.n_edges), 1, dt=0.1, steps=1, form="split")
    with pytest.raises(ValueError, match="form"):
        advect(m, rotation, np.zeros(m.n_vertices), 0, dt=0.1, steps=1, form="skew")


def test_callback_progress_and_early_stop():
    m = P.torus(24, 12)
    b0 = np.cos(_u(m.vertices))
    seen = []

    def cb(i, steps, state):
        seen.append((i, steps, state.copy()))
        return i < 5
    st = advect(m, rotation, b0, 0, dt=0.02, steps=20, scheme="rk4", record_every=3, callback=cb)
    assert [s[0] for s in seen] == [1, 2, 3, 4, 5] and seen[0][1] == 20
    assert st.stopped and st.steps_done == 5 and np.allclose(st.times, [0, 0.06, 0.1])
    full = advect(m, rotation, b0, 0, dt=0.02, steps=20, scheme="rk4", record_every=1, callback=lambda *a: None)
    assert not full.stopped and full.steps_done == 20 and len(full) == 21
    np.testing.assert_array_equal(st[-1], full[5])
    np.testing.assert_array_equal(seen[2][2], full[3])
    stepper = Advector(m, rotation, 0, dt=0.02, scheme="rk4")
    np.testing.assert_array_equal(stepper.advance(b0, 5), full[5])
    with pytest.raises(StepTooLarge) as info:
        Advector(m, rotation, 0, dt=100.0, scheme="euler", max_substeps=10)
    assert info.value.substeps > 10 and info.value.cfl == full.cfl_step


# ------------------------------------------------------------------ hyperviscous damping (the default)

def test_hyperviscous_damping_is_an_exact_contraction_that_keeps_constants():
    """The implicit damping step solves (M + h c S_w M^-1 S_w) x = M b: for every b the vertex-area
    norm does not grow, constants pass unchanged and the integral sum_v A_v b_v is conserved exactly
    (S_w 1 = 0, S_w symmetric)."""
    from dec.advection import hyperviscosity_stiffness
    m = P.polygon_torus(24, 12, jitter=0.2, seed=3)
    adv = Advector(m, rotation, 0, dt=0.002, scheme="euler", hyperviscosity=1.0)
    assert adv.substeps == 1
    S = hyperviscosity_stiffness(m, adv.flat)
    assert abs(S - S.T).max() == 0 and np.abs(S @ np.ones(m.n_vertices)).max() < 1e-14 * abs(S).max()
    a = m.vertex_areas
    zero = Advector(m, lambda p: 0 * p, 0, dt=0.002, scheme="euler", hyperviscosity=1.0)
    assert np.allclose(zero.advance(np.ones(m.n_vertices)), 1.0, rtol=0, atol=1e-13)
    rng = np.random.default_rng(0)
    b = rng.standard_normal(m.n_vertices)
    x = adv.advance(b)
    transported = b - 0.002 * (adv.L @ b)                  # the explicit Euler part of the step
    assert np.sqrt(a @ x**2) < np.sqrt(a @ transported**2)
    assert abs(a @ x - a @ transported) <= 1e-12 * np.abs(a * b).sum()
    assert np.abs(x - transported).max() > 1e-6         # and it does damp something


@pytest.mark.parametrize("mesh, bound", [("quad j0.2", 0.4), ("polygon j0.2", 0.4)])
def test_hyperviscosity_removes_the_blow_up_on_rough_meshes(mesh, bound):
    """Where the paper's operator blows up over one period (errors 2.9 and 8.3 measured), the default
    damping keeps the error below ``bound`` (0.37 / 0.36 measured) and the norm from growing."""
    if mesh == "quad j0.2":
        m = P.torus(48, 24, jitter=0.2, seed=1)
    else:
        m = P.polygon_torus(48, 24, jitter=0.2, seed=1)
    b0 = np.cos(_u(m.vertices)) * (1 + m.vertices[:, 2])
    run = lambda c: advect(m, rotation, b0, 0, dt=2 * np.pi / 200, steps=200, scheme="rk4",
                           record_every=200, hyperviscosity=c)
    err = lambda st: np.abs(st[-1] - b0).max() / np.abs(b0).max()
    raw, damped = run(0.0), run(None)
    assert err(raw) > 2.0 and err(damped) < bound, (err(raw), err(damped))
    assert damped.diagnostics[-1]["l2"][0] < damped.diagnostics[0]["l2"][0]


def test_hyperviscosity_costs_little_on_a_regular_torus_and_tames_the_poles():
    """Regular 48 x 24 torus: the default changes the period error by < 3 % (0.0848 -> 0.0856);
    a full turn about x across a UV sphere's pole fans: bounded (0.55 measured) instead of x 1e20."""
    st0, b0 = _period(24, "rk4")
    st1, _ = _period(24, "rk4", hyperviscosity=None)
    e0, e1 = (np.abs(s[-1] - b0).max() / np.abs(b0).max() for s in (st0, st1))
    assert abs(e1 - e0) < 0.03 * e0, (e0, e1)
    m = P.uv_sphere(32, 16)
    b0 = np.exp(-((m.vertices[:, 1] - 0.5) / 0.35) ** 2)
    flow = lambda p: np.stack([0 * p[:, 0], -p[:, 2], p[:, 1]], axis=1)
    st = advect(m, flow, b0, 0, dt=2 * np.pi / 400, steps=400, scheme="rk4", record_every=400)
    assert np.abs(st[-1] - b0).max() < 0.7 and st.diagnostics[-1]["l2"][0] < st.diagnostics[0]["l2"][0]


def test_hyperviscosity_is_checked_and_zero_forms_only():
    m = P.torus(12, 6)
    with pytest.raises(ValueError, match="0-forms"):
        advect(m, rotation, np.zeros(m.n_edges), 1, dt=0.1, steps=1, hyperviscosity=0.1)
    with pytest.raises(ValueError, match="hyperviscosity"):
        advect(m, rotation, np.zeros(m.n_vertices), 0, dt=0.1, steps=1, hyperviscosity=-1)
    st = advect(m, rotation, np.zeros(m.n_edges), 1, dt=0.1, steps=1)      # None: no damping of 1-forms
    assert st.steps_done == 1


@pytest.mark.parametrize("direct", [True, False])
def test_square_shift_solver_solves_the_fourth_order_system(direct):
    """(M + eps S M^-1 S) X = Y through one complex LU of M + i sqrt(eps) S (or CG above the size
    limit): residual at round-off / tolerance, real result, several right-hand sides at once."""
    import scipy.sparse as sp
    from dec.advection import hyperviscosity_stiffness
    from dec.solvers import square_shift_solver
    m = P.polygon_torus(24, 12, jitter=0.2, seed=2)
    S = hyperviscosity_stiffness(m, dec.DEC(m).as_flat(rotation))
    a = m.vertex_areas
    Y = np.random.default_rng(1).standard_normal((m.n_vertices, 3))
    f = square_shift_solver(a, S, 0.7) if direct else square_shift_solver(a, S, 0.7, max_direct_rows=0)
    X = f(Y)
    A = sp.diags(a) + 0.7 * (S @ sp.diags(1 / a) @ S)
    assert X.dtype == np.float64 and X.shape == Y.shape
    assert np.abs(A @ X - Y).max() <= (1e-12 if direct else 1e-8) * np.abs(Y).max()


def test_damping_is_the_same_on_a_scaled_copy():
    """The damping is a rate: the same rotation on a copy of the mesh scaled by 10 (so |X| x 10, edges
    x 10) gives the same states to round-off, with the default damping on."""
    m = P.polygon_torus(24, 12, jitter=0.2, seed=4)
    big = dec.PolyMesh.from_csr(10.0 * m.vertices, m.face_offsets, m.face_vertices)
    b0 = np.cos(_u(m.vertices)) * (1 + m.vertices[:, 2])
    run = lambda mesh: advect(mesh, rotation, b0, 0, dt=0.05, steps=10, scheme="rk4", record_every=10)[-1]
    small_run, big_run = run(m), run(big)
    assert np.abs(small_run - b0).max() > 1e-3                      # something happened
    assert np.abs(small_run - big_run).max() < 1e-10

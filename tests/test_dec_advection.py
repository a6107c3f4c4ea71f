"""Lie advection (dec.advect): periodicity on the torus, rotation on the sphere, schemes, CFL guard."""
import warnings

import numpy as np
import pytest

import dec
from dec import primitives as P
from dec.advection import AdvectionWarning, advect
from dec.validation import torus_Y


def rotation(p):
    return np.stack([-p[:, 1], p[:, 0], 0 * p[:, 0]], axis=1)


def _u(p):
    return np.arctan2(p[:, 1], p[:, 0])


def _period(N, scheme, steps=200, max_substeps=1000):
    m = P.torus(2 * N, N)
    b0 = np.cos(_u(m.vertices)) * (1 + m.vertices[:, 2])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AdvectionWarning)
        st = advect(m, rotation, b0, 0, dt=2 * np.pi / steps, steps=steps, scheme=scheme,
                    record_every=steps, max_substeps=max_substeps)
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

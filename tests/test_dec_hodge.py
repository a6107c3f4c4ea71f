"""Helmholtz–Hodge decomposition (dec.hodge_decomposition): exact identities and recovery of known parts."""
import numpy as np
import pytest

import dec
from dec import primitives as P
from dec.hodge_decomposition import betti1, harmonic_basis, hodge_decomposition, inner_product

from meshes import data_mesh

R, r = 1.0, 0.5


def harmonic_u(p):
    """du as a vector field, (-y, x, 0)/rho^2: closed and co-closed on a torus of revolution."""
    rho2 = p[:, 0] ** 2 + p[:, 1] ** 2
    return np.stack([-p[:, 1] / rho2, p[:, 0] / rho2, 0 * rho2], axis=1)


def torus_normal(p):
    rho = np.hypot(p[:, 0], p[:, 1])
    c = np.stack([R * p[:, 0] / rho, R * p[:, 1] / rho, 0 * rho], axis=1)
    n = p - c
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def cogradient_z(p):
    """n x grad z: divergence-free, exactly coexact (the rotated gradient of z)."""
    return np.cross(torus_normal(p), np.tile([0.0, 0.0, 1.0], (len(p), 1)))


def _rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("jitter", [0.0, 0.2])
def test_torus_parts_recovered_with_decreasing_error(jitter):
    errs = []
    for N in (8, 16, 32):
        m = P.torus(2 * N, N, R, r, jitter=jitter, seed=N)
        ops = dec.DEC(m)
        h, c = ops.flat(harmonic_u), ops.flat(cogradient_z)
        g = ops.d0 @ (m.vertices[:, 0] * m.vertices[:, 2] + np.sin(m.vertices[:, 1]))
        res = hodge_decomposition(m, h + c + g)
        errs.append((_rel(res.harmonic, h), _rel(res.coexact, c), _rel(res.exact, g)))
        assert res.residuals["sum"] < 1e-12
        assert res.residuals["d1_exact"] < 1e-14
    errs = np.array(errs)
    decreasing = (np.diff(errs, axis=0) < 0) | (errs[1:] < 1e-9)
    assert decreasing.all(), errs                                                # all three errors decrease
    assert errs[-1].max() < (0.05 if jitter else 0.02)


def test_pure_gradient_is_exact_and_pure_curl_is_coexact_exactly():
    m = P.torus(24, 12, jitter=0.3, seed=2)
    ops = dec.DEC(m)
    g = ops.d0 @ np.random.default_rng(3).standard_normal(m.n_vertices)
    res = hodge_decomposition(m, g)
    np.testing.assert_allclose(res.exact, g, atol=1e-9 * np.abs(g).max())
    assert np.abs(res.coexact).max() < 1e-9 * np.abs(g).max() and np.abs(res.harmonic).max() < 1e-9 * np.abs(g).max()
    W = inner_product(m, "dual")
    c = (ops.d1.T @ np.random.default_rng(4).standard_normal(m.n_faces)) / W.diagonal()
    res = hodge_decomposition(m, c, inner="dual")
    np.testing.assert_allclose(res.coexact, c, atol=1e-9 * np.abs(c).max())
    assert np.abs(res.exact).max() < 1e-9 * np.abs(c).max()


def test_parts_are_W_orthogonal_closed_and_coclosed():
    m = P.torus(24, 12, jitter=0.3, seed=1)
    omega = np.random.default_rng(0).standard_normal(m.n_edges)
    res = hodge_decomposition(m, omega)
    rr = res.residuals
    assert max(rr["cos_exact_coexact"], rr["cos_exact_harmonic"], rr["cos_coexact_harmonic"]) < 1e-8
    assert rr["d1_harmonic"] < 1e-8 and rr["codiff_W_harmonic"] < 1e-8
    assert rr["sum"] < 1e-10
    assert rr["codiff_pv_harmonic"] > 1e-4          # PV's delta_1 is not the W-adjoint: measured, not zero
    ops = dec.DEC(m)
    W = inner_product(m)
    np.testing.assert_allclose(W @ res.coexact, ops.d1.T @ res.beta, atol=1e-8 * np.abs(ops.d1.T @ res.beta).max())


def test_sphere_has_no_harmonic_part_and_cogradient_is_coexact():
    m = P.uv_sphere(32, 16)
    ops = dec.DEC(m)
    z = m.vertices[:, 2]
    cog = ops.flat(lambda p: np.cross(p / np.linalg.norm(p, axis=1, keepdims=True),
                                      np.tile([0.0, 0.0, 1.0], (len(p), 1))))
    omega = ops.d0 @ z + cog
    res = hodge_decomposition(m, omega)
    assert np.abs(res.harmonic).max() < 1e-8 * np.abs(omega).max()
    assert _rel(res.coexact, cog) < 0.02
    assert betti1(m) == 0 and harmonic_basis(m).shape == (m.n_edges, 0)


@pytest.mark.parametrize("name, genus", [("catmark_torus", 1), ("catmark_toroidal_tet", 3), ("spot_control_mesh", 0)])
def test_harmonic_basis_has_2g_closed_coclosed_elements(name, genus):
    m = data_mesh(name)
    B = harmonic_basis(m)
    assert B.shape == (m.n_edges, 2 * genus)
    if not genus:
        return
    ops = dec.DEC(m)
    W = inner_product(m)
    assert np.abs(ops.d1 @ B).max() < 1e-8
    assert np.abs(ops.d0.T @ (W @ B)).max() < 1e-8
    np.testing.assert_allclose(B.T @ (W @ B), np.eye(2 * genus), atol=1e-10)


def test_betti_number_with_boundary():
    # an annulus (one hole): b1 = 1; a disk: 0
    assert betti1(P.grid(4)) == 0
    v = P.grid_vertices(3)
    faces = [[j * 4 + i, j * 4 + i + 1, (j + 1) * 4 + i + 1, (j + 1) * 4 + i] for j in range(3) for i in range(3)
             if (i, j) != (1, 1)]
    ann = dec.PolyMesh(v, faces)
    assert betti1(ann) == 1 and harmonic_basis(ann).shape[1] == 1


def test_two_components_and_bad_input():
    m = P.torus(12, 6)
    omega = np.random.default_rng(1).standard_normal(m.n_edges)
    two = hodge_decomposition(m, omega, components=2)
    three = hodge_decomposition(m, omega)
    np.testing.assert_allclose(two.coexact, three.coexact + three.harmonic, atol=1e-12)
    assert not two.harmonic.any()
    with pytest.raises(ValueError, match="edge values"):
        hodge_decomposition(m, omega[:-1])

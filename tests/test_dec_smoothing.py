"""Mean-curvature flow and the stabilised PV Laplacian it defaults to (spec §6.1, §8.2)."""
import numpy as np
import pytest
import scipy.linalg as sl

import dec
from dec import primitives as P
from dec.smoothing import DEFAULT_LAPLACIAN

from meshes import data_mesh


def _noisy_sphere(seed=0, amp=0.3):
    m = P.uv_sphere(48, 24)
    rng = np.random.default_rng(seed)
    n = m.vertices / np.linalg.norm(m.vertices, axis=1, keepdims=True)
    return m.with_vertices(m.vertices + amp * m.mean_edge_length * rng.standard_normal((m.n_vertices, 1)) * n)


def _kernel_dim(L):
    s = sl.svdvals(L.toarray())
    return int(np.sum(s < 1e-9 * s.max()))


@pytest.mark.parametrize("mesh, pv, stable", [
    (lambda: P.torus(16, 8), 24, 1),          # spec §8.2: 24 for PV
    (lambda: P.torus(15, 9), 1, 1),
    (lambda: P.grid(10), 22, 3),              # open planar: {1, x, y} are harmonic (LIN everywhere)
    (lambda: P.hexquad(10), 66, 3),
])
def test_stabilised_pv_has_no_spurious_kernel(mesh, pv, stable):
    m = mesh()
    assert _kernel_dim(dec.LAPLACIANS["pv"](m)[0]) == pv
    assert _kernel_dim(dec.LAPLACIANS["pv_stable"](m)[0]) == stable


def test_checkerboard_is_in_pv_kernel_but_not_in_stable():
    m = P.grid(8)
    i, j = np.meshgrid(np.arange(9), np.arange(9))
    checker = ((-1.0) ** (i + j)).ravel()
    assert np.abs(dec.LAPLACIANS["pv"](m)[0] @ checker).max() < 1e-12
    assert np.abs(dec.LAPLACIANS["pv_stable"](m)[0] @ checker).max() > 1.0


@pytest.mark.parametrize("mesh", [lambda: P.hexquad(8, jitter=0.2, seed=1), lambda: P.grid(7, "tri", jitter=0.3),
                                  lambda: data_mesh("tetris"), lambda: data_mesh("L-plane")])
def test_stabilised_pv_keeps_linear_precision(mesh):
    m = mesh()
    L = dec.LAPLACIANS["pv_stable"](m)[0]
    scale = abs(L).sum(axis=1).max() * np.abs(m.vertices).max()
    assert np.abs(L @ m.vertices).max() < 1e-13 * scale
    assert np.abs(L @ np.ones(m.n_vertices)).max() < 1e-13 * abs(L).sum(axis=1).max()


def test_default_is_the_stabilised_pv_and_it_smooths_quad_noise():
    assert DEFAULT_LAPLACIAN == "pv_stable"
    m = _noisy_sphere()
    r0 = dec.roughness(m)
    drop = {lap: 1 - dec.roughness(m, dec.mean_curvature_flow(m, None, dt=0.5, laplacian=lap)) / r0
            for lap in ("pv", "aw11", "pv_stable")}
    assert drop["pv"] < 0.15                       # spec §8.2: PV barely smooths (8 %)
    assert drop["aw11"] > 0.5
    assert drop["pv_stable"] > drop["aw11"]


def test_flow_fixes_boundary_and_pinned_and_keeps_a_plane_flat():
    m = P.grid(12, "quad", jitter=0.3, seed=3)
    rng = np.random.default_rng(1)
    v = m.vertices.copy()
    v[~m.boundary_vertices, 2] += 0.05 * rng.standard_normal((~m.boundary_vertices).sum())
    pinned = np.zeros(m.n_vertices, dtype=bool)
    pinned[[40, 41]] = True
    out = dec.mean_curvature_flow(v, [list(m.face(f)) for f in range(m.n_faces)], dt=1.0, iterations=5,
                                  fixed=pinned)
    fixed = m.boundary_vertices | pinned
    np.testing.assert_array_equal(out[fixed], v[fixed])
    free = ~fixed
    assert np.abs(out[free, 2]).max() < 0.5 * np.abs(v[free, 2]).max()
    # linear precision: a flat jittered plane (z = 0) does not move at all
    flat = dec.mean_curvature_flow(m.vertices, [list(m.face(f)) for f in range(m.n_faces)], dt=1.0, iterations=3)
    np.testing.assert_allclose(flat, m.vertices, atol=1e-9)


def test_flow_is_scale_free():
    m = _noisy_sphere(seed=2)
    a = dec.mean_curvature_flow(m, None, dt=1.0, iterations=2, tol=1e-10)
    b = dec.mean_curvature_flow(m.with_vertices(m.vertices * 1e4 + 3e5), None, dt=1.0, iterations=2, tol=1e-10)
    np.testing.assert_allclose((b - 3e5) / 1e4, a, atol=1e-9)
    # at the default solver accuracy (1e-4 mean edge lengths RMS) the result is as scale-free
    c = dec.mean_curvature_flow(m.with_vertices(m.vertices * 1e-3 - 7.0), None, dt=1.0, iterations=2)
    assert np.abs((c + 7.0) / 1e-3 - a).max() < 2e-3 * m.mean_edge_length


def test_preserve_volume_and_degenerate_parameters():
    m = _noisy_sphere(seed=3)
    v0 = dec.enclosed_volume(m)
    out = dec.mean_curvature_flow(m, None, dt=5.0, iterations=3, preserve_volume=True)
    assert dec.enclosed_volume(m, out) == pytest.approx(v0, rel=1e-10)
    assert dec.enclosed_volume(m, dec.mean_curvature_flow(m, None, dt=5.0, iterations=3)) < 0.95 * v0
    np.testing.assert_array_equal(dec.mean_curvature_flow(m, None, dt=0.0), m.vertices)
    np.testing.assert_array_equal(dec.mean_curvature_flow(m, None, dt=1.0, iterations=0), m.vertices)
    with pytest.raises(ValueError, match="closed mesh"):
        dec.mean_curvature_flow(P.grid(4), None, dt=1.0, preserve_volume=True)
    with pytest.raises(ValueError, match="unknown Laplacian"):
        dec.mean_curvature_flow(m, None, dt=1.0, laplacian="nope")
    with pytest.raises(ValueError, match="dt"):
        dec.mean_curvature_flow(m, None, dt=float("nan"))


def test_rebuild_false_uses_the_input_laplacian():
    m = _noisy_sphere(seed=4)
    one = dec.mean_curvature_flow(m, None, dt=1.0, iterations=2, rebuild=False, laplacian="pv_stable",
                                  tol=1e-10)
    L, _ = dec.LAPLACIANS["pv_stable"](m)
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla
    tau = m.mean_edge_length ** 2
    A = (sp.identity(m.n_vertices) + tau * L).tocsc()
    expect = sla.spsolve(A, sla.spsolve(A, m.vertices))
    np.testing.assert_allclose(one, expect, atol=1e-11)


def test_unused_vertices_stay_and_csr_faces_accepted():
    m = data_mesh("spot_control_mesh")
    v = np.vstack([m.vertices, [[9.0, 9.0, 9.0]]])
    out = dec.mean_curvature_flow(v, (m.face_offsets, m.face_vertices), dt=0.5)
    np.testing.assert_array_equal(out[-1], [9.0, 9.0, 9.0])
    assert dec.roughness(m, out[:-1]) < dec.roughness(m)

"""Exact algebraic identities of the polygonal DEC (spec §2–§5, §7.4, §8.1)."""
import numpy as np
import pytest

import dec
from dec import primitives as P
from dec.hodge import face_star1_blocks, side_vectors
from dec.incidence import restrict_1form
from dec.wedge import wedge11_operator

from meshes import ALL, CURVED, PLANAR

RNG = np.random.default_rng(12345)


def _rand(n, *shape):
    return RNG.standard_normal((n,) + shape)


@pytest.fixture(params=list(ALL), scope="module")
def mesh(request):
    return ALL[request.param]()


@pytest.fixture(params=list(PLANAR), scope="module")
def planar(request):
    return PLANAR[request.param]()


def _scale(A):
    """Max absolute row sum: the size an O(eps) rounding error is measured against."""
    return float(abs(A).sum(axis=1).max())


# ---------------------------------------------------------------- d and the wedge product (§1, §2)
def test_d1_d0_is_exactly_zero(mesh):
    ops = dec.DEC(mesh)
    prod = (ops.d1 @ ops.d0).tocsr()
    prod.eliminate_zeros()
    assert prod.nnz == 0


def test_leibniz_00(mesh):
    ops = dec.DEC(mesh)
    a, b = _rand(mesh.n_vertices), _rand(mesh.n_vertices)
    lhs = ops.d0 @ ops.wedge(a, 0, b, 0)
    rhs = ops.wedge(ops.d0 @ a, 1, b, 0) + ops.wedge(a, 0, ops.d0 @ b, 1)
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * np.abs(lhs).max())


def test_leibniz_01(mesh):
    ops = dec.DEC(mesh)
    a, beta = _rand(mesh.n_vertices), _rand(mesh.n_edges)
    lhs = ops.d1 @ ops.wedge(a, 0, beta, 1)
    rhs = ops.wedge(ops.d0 @ a, 1, beta, 1) + ops.wedge(a, 0, ops.d1 @ beta, 2)
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * np.abs(lhs).max())


def test_wedge11_antisymmetric(mesh):
    ops = dec.DEC(mesh)
    a, b = _rand(mesh.n_edges), _rand(mesh.n_edges)
    np.testing.assert_allclose(ops.wedge(a, 1, b, 1), -ops.wedge(b, 1, a, 1), rtol=0, atol=1e-13)
    assert np.abs(ops.wedge(a, 1, a, 1)).max() < 1e-13


def test_wedge_graded_commutativity_and_degrees(mesh):
    ops = dec.DEC(mesh)
    a, beta, w = _rand(mesh.n_vertices), _rand(mesh.n_edges), _rand(mesh.n_faces)
    np.testing.assert_array_equal(ops.wedge(beta, 1, a, 0), ops.wedge(a, 0, beta, 1))
    np.testing.assert_array_equal(ops.wedge(w, 2, a, 0), ops.wedge(a, 0, w, 2))
    with pytest.raises(ValueError):
        ops.wedge(beta, 1, w, 2)


def test_wedge_matches_sparse_operator(mesh):
    ops = dec.DEC(mesh)
    a, b = _rand(mesh.n_edges), _rand(mesh.n_edges)
    W = wedge11_operator(mesh, b)
    np.testing.assert_allclose(W @ a, ops.wedge(a, 1, b, 1), rtol=0, atol=1e-13)


def test_associativity_fails_generically_and_holds_for_constant(mesh):
    ops = dec.DEC(mesh)
    a, b, g = _rand(mesh.n_vertices), _rand(mesh.n_vertices), _rand(mesh.n_edges)
    left = ops.wedge(ops.wedge(a, 0, b, 0), 0, g, 1)
    right = ops.wedge(a, 0, ops.wedge(b, 0, g, 1), 1)
    assert np.abs(left - right).max() > 1e-3 * np.abs(left).max()
    c = np.full(mesh.n_vertices, 2.5)
    left = ops.wedge(ops.wedge(c, 0, b, 0), 0, g, 1)
    right = ops.wedge(c, 0, ops.wedge(b, 0, g, 1), 1)
    np.testing.assert_allclose(left, right, rtol=0, atol=1e-13 * np.abs(left).max())
    # (a ^ beta) ^ gamma vs a ^ (beta ^ gamma) for a 0-form and two 1-forms
    be = _rand(mesh.n_edges)
    left = ops.wedge(ops.wedge(a, 0, be, 1), 1, g, 1)
    right = ops.wedge(a, 0, ops.wedge(be, 1, g, 1), 2)
    assert np.abs(left - right).max() > 1e-3 * np.abs(left).max()
    left = ops.wedge(ops.wedge(c, 0, be, 1), 1, g, 1)
    right = ops.wedge(c, 0, ops.wedge(be, 1, g, 1), 2)
    np.testing.assert_allclose(left, right, rtol=0, atol=1e-13 * np.abs(left).max())


def test_wedge_matrix_coefficients():
    # n = 3: simplicial 1/6, n = 4: cubical 1/4 with opposite sides decoupled, n = 5, 6 per spec §2
    assert dec.wedge_matrix(3)[0, 1] == pytest.approx(1 / 6) and dec.wedge_matrix(3)[0, 2] == pytest.approx(-1 / 6)
    W4 = dec.wedge_matrix(4)
    assert W4[0, 1] == 0.25 and W4[0, 2] == 0 and W4[0, 3] == -0.25
    assert dec.wedge_matrix(5)[0, 1] == pytest.approx(0.3) and dec.wedge_matrix(5)[0, 2] == pytest.approx(0.1)
    W6 = dec.wedge_matrix(6)
    assert W6[0, 1] == pytest.approx(1 / 3) and W6[0, 2] == pytest.approx(1 / 6) and W6[0, 3] == 0
    for n in range(3, 12):
        W = dec.wedge_matrix(n)
        np.testing.assert_array_equal(W, -W.T)
        np.testing.assert_allclose(W, np.roll(np.roll(W, 1, 0), 1, 1))   # circulant


@pytest.mark.parametrize("kind", ["tri", "quad"])
def test_wedge11_equals_simplicial_and_cubical_formula(kind):
    m = P.grid(5, kind, jitter=0.2, seed=4)
    ops = dec.DEC(m)
    a, b = _rand(m.n_edges), _rand(m.n_edges)
    got = ops.wedge(a, 1, b, 1)
    (g,) = m.groups
    af, bf = restrict_1form(g, a), restrict_1form(g, b)
    an, bn = np.roll(af, -1, axis=1), np.roll(bf, -1, axis=1)
    coef = 1 / 6 if kind == "tri" else 1 / 4
    expect = coef * np.sum(af * bn - an * bf, axis=1)
    np.testing.assert_allclose(got[g.faces], expect, rtol=0, atol=1e-14)


def test_W_times_side_vectors_is_minus_centred_midpoints(mesh):
    for g in mesh.groups:
        e, b = side_vectors(mesh, g)
        np.testing.assert_allclose(np.einsum("ij,fjd->fid", dec.wedge_matrix(g.n), e), -b,
                                   rtol=0, atol=1e-14 * max(1.0, np.abs(b).max()))


# ---------------------------------------------------------------- exactness on constant forms (§2, §3.3)
def _const_flat(m, a):
    return m.edge_vectors @ a


def _in_plane(m, a):
    """Project a constant vector into the plane of a planar mesh."""
    n = m.face_normals[0]
    return a - (a @ n) * n


def test_constant_forms_wedge_exact_on_planar_faces(planar):
    ops = dec.DEC(planar)
    a, b = _in_plane(planar, np.array([0.3, -1.2, 0.4])), _in_plane(planar, np.array([2.0, 0.7, -0.3]))
    got = ops.wedge(_const_flat(planar, a), 1, _const_flat(planar, b), 1)
    expect = (planar.face_normals @ np.cross(a, b)) * planar.face_areas
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-14 * np.abs(expect).max())


def test_constant_forms_star1_exact_on_planar_faces(planar):
    ops = dec.DEC(planar)
    a = _in_plane(planar, np.array([0.3, -1.2, 0.4]))
    n = planar.face_normals[0]
    alpha = _const_flat(planar, a)
    # per face K_f a^flat = (n_f x a)^flat on side values
    for g in planar.groups:
        K = face_star1_blocks(planar, g)
        got = np.einsum("fik,fk->fi", K, restrict_1form(g, alpha))
        e, _ = side_vectors(planar, g)
        expect = e @ np.cross(n, a)
        np.testing.assert_allclose(got, expect, rtol=0, atol=1e-13)
    # and globally: star dx = dy, star dy = -dx
    np.testing.assert_allclose(ops.star1 @ alpha, _const_flat(planar, np.cross(n, a)), rtol=0, atol=1e-13)


def test_sharp_of_flat_exact_for_constant_fields(planar):
    ops = dec.DEC(planar)
    a = _in_plane(planar, np.array([0.3, -1.2, 0.4]))
    u = ops.sharp(_const_flat(planar, a))
    np.testing.assert_allclose(u, np.tile(a, (planar.n_faces, 1)), rtol=0, atol=1e-13)
    np.testing.assert_allclose(ops.sharp(_const_flat(planar, a), at="vertices"),
                               np.tile(a, (planar.n_vertices, 1)), rtol=0, atol=1e-13)


def test_sharp_unit_square():
    m = dec.PolyMesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2, 3]])
    dx = dec.flat(m, lambda p: np.tile([1.0, 0, 0], (len(p), 1)))
    np.testing.assert_allclose(dec.sharp(m, dx), [[1.0, 0.0, 0.0]], atol=1e-15)


def test_flat_forms_agree_for_linear_fields(mesh):
    # vertex trapezoid, face average and quadrature flats are all exact for constant fields
    a = np.array([0.4, -0.1, 0.9])
    ops = dec.DEC(mesh)
    exact = _const_flat(mesh, a)
    np.testing.assert_allclose(ops.flat(lambda p: np.tile(a, (len(p), 1))), exact, atol=1e-13)
    np.testing.assert_allclose(ops.flat(np.tile(a, (mesh.n_vertices, 1))), exact, atol=1e-13)
    np.testing.assert_allclose(ops.flat(np.tile(a, (mesh.n_faces, 1)), at="faces"), exact, atol=1e-13)


# ---------------------------------------------------------------- stars (§3)
def test_star2_star0_of_one_is_one_but_not_identity(mesh):
    ops = dec.DEC(mesh)
    one = np.ones(mesh.n_vertices)
    np.testing.assert_allclose(ops.star2 @ (ops.star0 @ one), one, rtol=0, atol=1e-14)
    u = _rand(mesh.n_vertices)
    assert np.abs(ops.star2 @ (ops.star0 @ u) - u).max() > 1e-2       # star star != id (§3.2)


def test_star1_star1_is_not_minus_identity(mesh):
    ops = dec.DEC(mesh)
    a = _rand(mesh.n_edges)
    assert np.abs(ops.star1 @ (ops.star1 @ a) + a).max() > 1e-2


def test_star1_blocks_two_forms_agree(mesh):
    # K_f = (1/|f|) E E^T W^T = -(1/|f|) E Bbar^T (spec §3.3)
    for g in mesh.groups:
        e, _ = side_vectors(mesh, g)
        area = mesh.face_areas[g.faces][:, None, None]
        K1 = np.einsum("fid,fkd,jk->fij", e, e, dec.wedge_matrix(g.n)) / area
        np.testing.assert_allclose(face_star1_blocks(mesh, g), K1, rtol=0, atol=1e-12 * np.abs(K1).max())


def test_one_form_inner_product_is_symmetric_psd_and_consistent_with_star(mesh):
    # <a, b>_1 = sum_f a_f^T W K_f b_f (spec §3.4)
    ops = dec.DEC(mesh)
    M1 = ops.inner_product(1)
    assert abs(M1 - M1.T).max() < 1e-13 * abs(M1).max()
    a, b = _rand(mesh.n_edges), _rand(mesh.n_edges)
    via_star = sum(np.einsum("fi,ij,fjk,fk->", restrict_1form(g, a), dec.wedge_matrix(g.n),
                             face_star1_blocks(mesh, g), restrict_1form(g, b)) for g in mesh.groups)
    assert a @ (M1 @ b) == pytest.approx(via_star, rel=1e-10)
    assert a @ (M1 @ a) >= 0


# ---------------------------------------------------------------- contraction, Laplacian (§5)
def test_interior_product_signs_on_a_square():
    m = P.grid(3, "quad")
    ops = dec.DEC(m)
    ex = lambda p: np.tile([1.0, 0, 0], (len(p), 1))
    X = ops.flat(ex)
    np.testing.assert_allclose(ops.interior(X, X, 1), 1.0, atol=1e-14)               # i_X dx = 1
    area = m.face_areas                                                              # dx ^ dy
    dy = ops.flat(lambda p: np.tile([0, 1.0, 0], (len(p), 1)))
    np.testing.assert_allclose(ops.interior(X, area, 2), dy, atol=1e-14)             # i_X dx^dy = dy
    assert ops.interior(X, np.ones(m.n_vertices), 0).size == 0                        # i_X on 0-forms


def test_laplacian_kills_constants(mesh):
    ops = dec.DEC(mesh)
    L = ops.laplacian(0)
    assert np.abs(L @ np.ones(mesh.n_vertices)).max() <= 1e-13 * _scale(L)


def test_laplacian_linear_precision_on_planar_meshes_at_every_vertex(planar):
    ops = dec.DEC(planar)
    L = ops.laplacian(0)
    assert np.abs(L @ planar.vertices).max() <= 1e-13 * _scale(L) * np.abs(planar.vertices).max()


def test_laplacians_compose_from_codifferentials(mesh):
    ops = dec.DEC(mesh)
    a, w = _rand(mesh.n_edges), _rand(mesh.n_faces)
    np.testing.assert_allclose(ops.laplacian(1) @ a,
                               ops.d0 @ (ops.codifferential(1) @ a) + ops.codifferential(2) @ (ops.d1 @ a),
                               atol=1e-10 * _scale(ops.laplacian(1)))
    np.testing.assert_allclose(ops.laplacian(2) @ w, ops.d1 @ (ops.codifferential(2) @ w),
                               atol=1e-10 * _scale(ops.laplacian(2)))
    # delta_1 = -S2 d1 S1 applied step by step
    np.testing.assert_allclose(ops.codifferential(1) @ a, -(ops.star2 @ (ops.d1 @ (ops.star1 @ a))),
                               atol=1e-13 * _scale(ops.star2) * _scale(ops.d1) * _scale(ops.star1))


def test_lie_derivative_is_cartan_formula(mesh):
    ops = dec.DEC(mesh)
    X = _rand(mesh.n_edges)
    u, a, w = _rand(mesh.n_vertices), _rand(mesh.n_edges), _rand(mesh.n_faces)
    i1, i2 = ops.interior_matrix(X, 1), ops.interior_matrix(X, 2)
    np.testing.assert_allclose(ops.lie(X, u, 0), i1 @ (ops.d0 @ u), atol=1e-12)
    np.testing.assert_allclose(ops.lie(X, a, 1), i2 @ (ops.d1 @ a) + ops.d0 @ (i1 @ a), atol=1e-11)
    np.testing.assert_allclose(ops.lie(X, w, 2), ops.d1 @ (i2 @ w), atol=1e-11)
    # i_X alpha = -star2((star1 alpha) ^ X), straight from the wedge (spec §5)
    np.testing.assert_allclose(ops.interior(X, a, 1), -(ops.star2 @ ops.wedge(ops.star1 @ a, 1, X, 1)), atol=1e-12)
    np.testing.assert_allclose(ops.interior(X, w, 2), ops.star1 @ ops.wedge(ops.star2 @ w, 0, X, 1), atol=1e-12)


def test_channels_broadcast(mesh):
    ops = dec.DEC(mesh)
    rgb = _rand(mesh.n_vertices, 3)
    X = _rand(mesh.n_edges)
    out = ops.lie(X, rgb, 0)
    for c in range(3):
        np.testing.assert_allclose(out[:, c], ops.lie(X, rgb[:, c], 0), atol=1e-13)


@pytest.mark.parametrize("name", ["quad jittered", "hexquad", "spot cage (tri/quad/pent)", "hexaSphere (5/6/7-gons)"])
def test_pv_laplacian_is_not_symmetric(name):
    # spec §8.1: A_v Delta_0 is not symmetric (relative asymmetry 0.1-1.1): a "No free lunch" trade-off
    m = ALL[name]()
    S = m.vertex_areas[:, None] * dec.DEC(m).laplacian(0).toarray()
    assert np.abs(S - S.T).max() > 0.05 * np.abs(S).max()


def test_areas_and_normals():
    m = P.grid(4, "quad", jitter=0.2, seed=9)
    assert m.face_areas.sum() == pytest.approx(4.0, rel=1e-14)
    assert m.vertex_areas.sum() == pytest.approx(4.0, rel=1e-14)
    np.testing.assert_allclose(m.face_normals, np.tile([0, 0, 1.0], (m.n_faces, 1)), atol=1e-15)
    s = P.uv_sphere(16, 8)
    out = np.einsum("fd,fd->f", s.face_normals, s.face_centroids)
    assert (out > 0).all()                                       # outward


def test_direct_laplacian_assembly_equals_operator_product(mesh):
    # Delta_0 is assembled per face without S1; it must equal delta_1 d0 = -S2 d1 S1 d0 (spec §5)
    ops = dec.DEC(mesh)
    product = -(ops.star2 @ (ops.d1 @ (ops.star1 @ ops.d0)))
    tol = 1e-13 * _scale(ops.star2) * _scale(ops.d1) * _scale(ops.star1) * _scale(ops.d0)
    assert abs(ops.laplacian(0) - product).max() <= tol

"""Property-based fuzzing of the DEC core with hypothesis (issue 7).

Random *valid* polygon meshes: an n x m quad grid whose cells are randomly split into triangles and
merged with neighbours into polygons of degree 3-8, with random holes (a random boundary), random
in-plane jitter and, for the curved variant, random heights. On every one the exact identities hold
(d1 d0 = 0 exactly, Leibniz for 0-forms, Delta_0 1 = 0, linear precision on planar meshes) and
nothing raises except ``dec.MeshError`` (removing faces can, rarely, leave no faces at all).

Random *invalid* input (out-of-range or negative indices, repeated indices, short faces, wrong
types, ragged or flat lists, garbage offsets, non-finite or misshapen coordinates): always
``dec.MeshError``, never another exception type.
"""
import atexit
import shutil
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

import dec

import robustness_log

# Deterministic (derandomize, no example database) and nothing written into the checkout: the
# cache hypothesis keeps even without a database goes to a throw-away directory.
_HOME = tempfile.mkdtemp(prefix="dec_hypothesis_")
atexit.register(shutil.rmtree, _HOME, ignore_errors=True)
set_hypothesis_home_dir(_HOME)

FUZZ = settings(max_examples=100, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

#: examples run per property, written to the robustness report
EXAMPLES = {}


@pytest.fixture(scope="module", autouse=True)
def _record_examples():
    yield
    for name, (count, what) in EXAMPLES.items():
        robustness_log.record("fuzz", test=name, examples=count, checked=what)


def _count(name, what):
    n, _ = EXAMPLES.get(name, (0, what))
    EXAMPLES[name] = (n + 1, what)


# ---------------------------------------------------------------------------------------- meshes

def _merge(a, b):
    """The polygon covering faces a and b when they share exactly one edge and no other vertex
    (then it is simple and keeps the common orientation), else None."""
    common = set(a) & set(b)
    if len(common) != 2:
        return None
    n = len(a)
    for i in range(n):
        u, v = a[i], a[(i + 1) % n]
        if {u, v} == common:
            break
    else:
        return None                   # the two shared vertices are not an edge of a
    j = b.index(v)
    if b[(j + 1) % len(b)] != u:      # b must run v -> u (opposite direction): same orientation
        return None
    # a from v around to u, then b from u around to v (without repeating u and v)
    ka = [a[(i + 1 + k) % n] for k in range(n)]                # starts at v, ends at u
    kb = [b[(j + 1 + k) % len(b)] for k in range(len(b))]      # starts at u, ends at v
    return ka + kb[1:-1]


@st.composite
def polygon_meshes(draw, planar=True):
    """(vertices, faces) of a random valid polygon mesh in the z = 0 plane (or with heights)."""
    nx, ny = draw(st.integers(2, 6)), draw(st.integers(1, 5))
    h = 1.0
    xy = np.array([(i * h, j * h) for j in range(ny + 1) for i in range(nx + 1)], dtype=float)
    faces = []
    for j in range(ny):
        for i in range(nx):
            a = j * (nx + 1) + i
            quad = [a, a + 1, a + nx + 2, a + nx + 1]
            split = draw(st.sampled_from([None, 0, 1]))
            if split is None:
                faces.append(quad)
            else:
                s = split
                faces += [[quad[s], quad[s + 1], quad[(s + 2) % 4]],
                          [quad[(s + 2) % 4], quad[(s + 3) % 4], quad[s]]]
    # merge random neighbours into larger polygons (degree <= 8)
    for _ in range(draw(st.integers(0, len(faces)))):
        if len(faces) < 2:
            break
        i = draw(st.integers(0, len(faces) - 1))
        partners = [k for k in range(len(faces)) if k != i and len(set(faces[i]) & set(faces[k])) == 2]
        if not partners:
            continue
        k = draw(st.sampled_from(partners))
        merged = _merge(faces[i], faces[k])
        if merged is None or len(merged) > 8:
            continue
        faces = [f for n, f in enumerate(faces) if n not in (i, k)] + [merged]
    # random boundary: drop some faces (holes, notches)
    n_drop = draw(st.integers(0, max(0, len(faces) // 3)))
    for _ in range(n_drop):
        if len(faces) > 1:
            faces.pop(draw(st.integers(0, len(faces) - 1)))
    # jitter every vertex a little (small enough that no face degenerates or folds)
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    amount = draw(st.floats(0.0, 0.15))
    xy = xy + amount * h * rng.uniform(-1, 1, xy.shape)
    z = np.zeros(len(xy)) if planar else draw(st.floats(0.0, 0.5)) * rng.standard_normal(len(xy))
    scale = draw(st.sampled_from([1.0, 1e-3, 1e4]))
    return scale * np.column_stack([xy, z]), faces


def _scale(A, mesh):
    """What an O(eps) rounding error of A is measured against: its largest row sum, but at least
    1 / (mean edge length)^2, the size of a Laplacian's entries. (On a mesh of single planar
    faces Delta_0 vanishes exactly, so its computed entries are rounding noise themselves.)"""
    return max(float(abs(A).sum(axis=1).max()), mesh.mean_edge_length ** -2)


def _identities(mesh, planar):
    ops = dec.DEC(mesh)
    prod = (ops.d1 @ ops.d0).tocsr()
    prod.eliminate_zeros()
    assert prod.nnz == 0                                                  # d1 d0 = 0, exactly
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal(mesh.n_vertices), rng.standard_normal(mesh.n_vertices)
    lhs = ops.d0 @ ops.wedge(a, 0, b, 0)
    rhs = ops.wedge(ops.d0 @ a, 1, b, 0) + ops.wedge(a, 0, ops.d0 @ b, 1)
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * max(np.abs(lhs).max(), 1e-300))
    L = ops.laplacian(0)
    assert np.abs(L @ np.ones(mesh.n_vertices)).max() <= 1e-12 * _scale(L, mesh)     # Delta_0 1 = 0
    if planar:                                                            # linear precision (LIN)
        x = mesh.vertices
        assert np.abs(L @ x).max() <= 1e-11 * _scale(L, mesh) * np.abs(x).max()


@FUZZ
@given(polygon_meshes(planar=True))
def test_random_planar_polygon_meshes_keep_the_exact_identities(case):
    _count("planar polygon meshes", "d1 d0 = 0 exactly; Leibniz (0,0); Delta_0 1 = 0; LIN")
    vertices, faces = case
    try:
        mesh = dec.PolyMesh(vertices, faces, drop_unused=True)
    except dec.MeshError:
        return
    assert max(len(f) for f in faces) <= 8
    _identities(mesh, planar=True)


@FUZZ
@given(polygon_meshes(planar=False))
def test_random_curved_polygon_meshes_keep_the_exact_identities_and_smooth(case):
    _count("non-planar polygon meshes",
           "d1 d0 = 0 exactly; Leibniz (0,0); Delta_0 1 = 0; one smoothing step finite or a clean error")
    vertices, faces = case
    try:
        mesh = dec.PolyMesh(vertices, faces, drop_unused=True)
    except dec.MeshError:
        return
    _identities(mesh, planar=False)
    try:
        out = dec.mean_curvature_flow(mesh, None, dt=0.5, iterations=1)
    except (dec.MeshError, dec.SmoothingError):
        return
    assert np.isfinite(out).all()


# ---------------------------------------------------------------------------------------- garbage

SQUARE = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]]

index = st.one_of(st.integers(-10, 12), st.integers(-2 ** 70, 2 ** 70))
garbage_item = st.one_of(index, st.floats(allow_nan=True, allow_infinity=True), st.none(),
                         st.text(max_size=3), st.booleans(), st.lists(st.integers(0, 5), max_size=3))
face = st.one_of(st.lists(index, min_size=0, max_size=9),
                 st.lists(st.integers(0, 5), min_size=0, max_size=9),           # repeats, short faces
                 st.lists(garbage_item, min_size=0, max_size=6),
                 index, st.text(max_size=4), st.none())
faces_garbage = st.one_of(st.lists(face, max_size=6), index, st.none(), st.text(max_size=5),
                          st.lists(st.integers(0, 5), max_size=8))              # a flat list


def _invalid(faces):
    """True unless ``faces`` is a valid face list for SQUARE (then PolyMesh may accept it)."""
    try:
        lists = [list(f) for f in faces]
    except TypeError:
        return True
    for f in lists:
        if len(f) < 3 or len(set(map(repr, f))) != len(f):
            return True
        if not all(isinstance(i, int) and 0 <= i < len(SQUARE) for i in f):
            return True
    return None                       # maybe valid: a valid mesh may be built


@FUZZ
@given(faces_garbage)
def test_random_invalid_face_lists_raise_only_mesh_error(faces):
    _count("invalid face lists", "only dec.MeshError (out of range, repeats, short faces, wrong types)")
    try:
        mesh = dec.PolyMesh(SQUARE, faces, drop_unused=True)
    except dec.MeshError:
        return
    assert not _invalid(faces), f"accepted invalid faces {faces!r}"
    assert mesh.n_faces == len(faces)


vertices_garbage = st.one_of(
    st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=4), max_size=7),
    st.lists(st.lists(st.one_of(st.floats(-1e3, 1e3), st.text(max_size=2), st.none()), min_size=3, max_size=3),
             min_size=6, max_size=6),
    st.none(), st.text(max_size=5), st.integers())


@FUZZ
@given(vertices_garbage)
def test_random_invalid_vertices_raise_only_mesh_error(vertices):
    _count("invalid vertex arrays", "only dec.MeshError (non-finite, misshapen, wrong types)")
    try:
        dec.PolyMesh(vertices, [[0, 1, 2, 3], [1, 4, 5, 2]])
    except dec.MeshError:
        return
    v = np.asarray(vertices, dtype=float)
    assert v.shape == (6, 3) and np.isfinite(v).all()


csr_garbage = st.tuples(
    st.one_of(st.lists(st.one_of(st.integers(-3, 12), st.floats(-3, 12)), max_size=5), st.none(),
              st.text(max_size=3)),
    st.one_of(st.lists(st.integers(-3, 8), max_size=12), st.lists(st.floats(allow_nan=True), max_size=6),
              st.none(), st.text(max_size=3)))


@FUZZ
@given(csr_garbage)
def test_random_invalid_csr_arrays_raise_only_mesh_error(offsets_and_corners):
    _count("invalid CSR arrays", "only dec.MeshError (offsets and corner lists of any shape and type)")
    offsets, corners = offsets_and_corners
    try:
        mesh = dec.PolyMesh.from_csr(SQUARE, offsets, corners, drop_unused=True)
    except dec.MeshError:
        return
    assert all(isinstance(i, int) for i in offsets) and all(isinstance(i, int) for i in corners)
    assert mesh.face_degree.min() >= 3

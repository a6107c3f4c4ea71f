"""PolyMesh construction and validation: bad input raises MeshError naming the offending element."""
import numpy as np
import pytest

import dec
from dec import primitives as P

from meshes import data_mesh

SQ = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]]


def test_counts_edges_and_orientation():
    m = dec.PolyMesh(SQ, [[0, 1, 2, 3], [1, 4, 5, 2]])
    assert (m.n_vertices, m.n_edges, m.n_faces) == (6, 7, 2)
    assert (m.edges[:, 0] < m.edges[:, 1]).all()
    assert m.boundary_edges.sum() == 6 and m.boundary_vertices.all()
    shared = np.flatnonzero(~m.boundary_edges)
    assert m.edges[shared].tolist() == [[1, 2]]
    np.testing.assert_allclose(m.face_areas, [1, 1])
    np.testing.assert_allclose(m.vertex_areas, [0.25, 0.5, 0.5, 0.25, 0.25, 0.25])


def test_from_csr_matches_list_input_and_accepts_loop_start():
    faces = [[0, 1, 2, 3], [1, 4, 5, 2]]
    a = dec.PolyMesh(SQ, faces)
    b = dec.PolyMesh.from_csr(SQ, [0, 4], [0, 1, 2, 3, 1, 4, 5, 2])          # Blender's loop_start
    c = dec.PolyMesh.from_csr(SQ, [0, 4, 8], np.array([0, 1, 2, 3, 1, 4, 5, 2], dtype=np.int32))
    for m in (b, c):
        np.testing.assert_array_equal(m.edges, a.edges)
        np.testing.assert_array_equal(m.corner_edge, a.corner_edge)


def test_several_components_and_boundary_are_valid():
    m = dec.PolyMesh(SQ + [[5, 5, 0], [6, 5, 0], [5, 6, 0]], [[0, 1, 2, 3], [1, 4, 5, 2], [6, 7, 8]])
    count, _ = m.vertex_components
    assert count == 2 and m.n_faces == 3


@pytest.mark.parametrize("verts, faces, message", [
    (SQ, [[0, 1, 2, 3], [1, 4, 9]], "face 1 uses vertex index 9"),
    (SQ, [[0, 1, -1]], "face 0 uses vertex index -1"),
    (SQ, [[0, 1, 2, 3], [1, 4]], "face 1 has 2 vertices"),
    (SQ, [[0, 1, 2, 1], [1, 4, 5, 2]], "face 0 repeats vertex 1"),
    (SQ, [[0, 1, 1, 2, 3], [1, 4, 5, 2]], "face 0 repeats vertex 1"),
    (SQ, [[0, 1, 2, 3], [2, 5, 4, 1]], "faces 0 and 1 both traverse edge 1-2"),
    (SQ, [[0, 1, 2, 3], [1, 4, 5, 2], [2, 3, 0, 1]], "faces 0 and 2 use the same vertices"),
    (SQ, [[0, 1, 2, 3], [1, 4, 5, 2], [1, 4, 5, 2]], "faces 1 and 2 use the same vertices"),
    (SQ + [[1, -1, 0]], [[0, 1, 2, 3], [1, 4, 5, 2], [1, 2, 6]], "edge 1-2 is shared by 3 faces"),
    ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], "face 0 has zero area"),
    ([[0, 0, 0], [1, 0, 0], [1, 1, np.nan], [0, 1, 0]], [[0, 1, 2, 3]], "vertex 2 has a non-finite"),
    ([[0, 0, 0], [1, 0, 0], [1, 1, np.inf], [0, 1, 0]], [[0, 1, 2, 3]], "vertex 2 has a non-finite"),
    (SQ, [[0, 1, 2, 3]], "vertex 4 is used by no face"),
    (SQ, [], "no faces"),
    (np.zeros((3, 2)), [[0, 1, 2]], "(n, 3)"),
    (SQ, [[0, 1.5, 2]], "integers"),
])
def test_bad_input_names_the_culprit(verts, faces, message):
    with pytest.raises(dec.MeshError, match=message.replace("(", r"\(").replace(")", r"\)")):
        dec.PolyMesh(verts, faces)


def test_drop_unused_vertices_and_map_back():
    v = SQ + [[9, 9, 9]]
    m = dec.PolyMesh(v, [[0, 1, 2, 3]], drop_unused=True)
    assert m.n_vertices == 4 and m.vertex_ids.tolist() == [0, 1, 2, 3]
    back = m.scatter_vertices(m.vertex_areas, fill=-1.0)
    assert back.shape == (7,) and back[4:].tolist() == [-1, -1, -1]
    m2 = dec.PolyMesh([[9, 9, 9]] + SQ[:4], [[1, 2, 3, 4]], drop_unused=True)
    assert m2.vertex_ids.tolist() == [1, 2, 3, 4]
    np.testing.assert_array_equal(m2.vertices, np.asarray(SQ[:4], float))


def test_real_bad_meshes_are_refused():
    with pytest.raises(dec.MeshError, match="shared by 3 faces"):
        data_mesh("catmark_fan")
    with pytest.raises(dec.MeshError, match="inconsistent orientation"):
        data_mesh("moebius")


def test_input_arrays_are_not_modified_and_positions_are_read_only():
    v = np.asarray(SQ, dtype=np.float64)
    f = np.array([[0, 1, 2, 3], [1, 4, 5, 2]])
    v0, f0 = v.copy(), f.copy()
    m = dec.PolyMesh(v, f)
    dec.DEC(m).laplacian(0)
    np.testing.assert_array_equal(v, v0)
    np.testing.assert_array_equal(f, f0)
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 5.0


def test_with_vertices_keeps_topology():
    m = P.grid(4)
    moved = m.with_vertices(m.vertices * 2.0)
    np.testing.assert_array_equal(moved.edges, m.edges)
    np.testing.assert_allclose(moved.face_areas, 4 * m.face_areas)
    with pytest.raises(dec.MeshError, match="zero area"):
        m.with_vertices(m.vertices * [1.0, 0.0, 0.0])


def test_euler_characteristic_of_bundled_meshes():
    assert data_mesh("spot_control_mesh").euler_characteristic == 2
    assert data_mesh("catmark_torus").euler_characteristic == 0
    assert data_mesh("catmark_toroidal_tet").euler_characteristic == -4


def test_errors_use_the_callers_vertex_numbering_after_dropping_unused():
    # vertex 0 is loose; the fin on edge 2-3 must be reported in the input numbering
    v = [[9, 9, 9]] + SQ + [[1, -1, 0]]
    faces = [[1, 2, 3, 4], [2, 5, 6, 3], [2, 3, 7]]
    with pytest.raises(dec.MeshError, match="edge 2-3 is shared by 3 faces") as info:
        dec.PolyMesh(v, faces, drop_unused=True)
    assert info.value.kind == "non_manifold" and info.value.edge == (2, 3) and info.value.faces == [0, 1, 2]


@pytest.mark.parametrize("faces, kind", [
    ([[0, 1, 2, 3], [2, 5, 4, 1]], "orientation"),
    ([[0, 1, 2, 3], [1, 4, 5, 2], [2, 3, 0, 1]], "duplicate_face"),
    ([[0, 1, 2, 1]], "repeated_vertex"),
    ([[0, 1, 9]], "index_range"),
])
def test_error_kinds(faces, kind):
    with pytest.raises(dec.MeshError) as info:
        dec.PolyMesh(SQ, faces, drop_unused=True)
    assert info.value.kind == kind


def test_check_vertices_refuses_exactly_what_with_vertices_refuses():
    m = P.cube_sphere(6)
    rng = np.random.default_rng(3)
    good = m.vertices * (1 + 0.05 * rng.standard_normal((m.n_vertices, 1)))
    m.check_vertices(good)                                   # no error
    bad = good.copy()
    for f in (9, 4):
        face = m.face(f)
        bad[face] = bad[face[0]]                             # faces 4 and 9 collapse to points
    nan = good.copy()
    nan[7, 1] = np.nan
    messages = []
    for positions in (bad, nan, good[:-1]):
        with pytest.raises(dec.MeshError) as expected:
            m.with_vertices(positions)
        with pytest.raises(dec.MeshError) as got:
            m.check_vertices(positions)
        assert str(got.value) == str(expected.value) and got.value.kind == expected.value.kind
        messages.append(str(got.value))
    assert messages[0].startswith("face 4 has zero area") and "2 such faces" in messages[0]


@pytest.mark.parametrize("name", ["catmark_nonquads", "L-plane", "hexaSphere"])
def test_edge_faces_are_the_faces_holding_each_edge(name):
    """edge_faces: the faces whose boundary contains the edge (both endpoints, as a side), the face
    of its lowest corner first, -1 in the second column exactly on boundary edges; shared by copies of
    the same topology."""
    m = data_mesh(name)
    ef = m.edge_faces
    sides = {}
    for f in range(m.n_faces):
        vs = list(m.face(f))
        for a, b in zip(vs, vs[1:] + vs[:1]):
            sides.setdefault(frozenset((int(a), int(b))), []).append(f)
    for e, (a, b) in enumerate(m.edges):
        expected = sorted(sides[frozenset((int(a), int(b)))])
        got = sorted(int(f) for f in ef[e] if f >= 0)
        assert got == expected
    np.testing.assert_array_equal(ef[:, 1] < 0, m.boundary_edges)
    first_corner = np.full(m.n_edges, m.n_corners)
    np.minimum.at(first_corner, m.corner_edge, np.arange(m.n_corners))
    np.testing.assert_array_equal(ef[:, 0], m.corner_face[first_corner])       # the lowest corner's face
    assert m.with_vertices(m.vertices * 2.0).edge_faces is ef

"""dec.TopologyCache: a hit is the same mesh as a fresh PolyMesh.from_csr, with the topology reused."""
import numpy as np
import pytest

import dec
from dec import MeshError, PolyMesh, TopologyCache, primitives
from dec.laplacians import LAPLACIANS


def _arrays(n=6, seed=0, extra_vertex=True):
    m = primitives.cube_sphere(n)
    rng = np.random.default_rng(seed)
    p = m.vertices * (1 + 0.05 * rng.standard_normal((m.n_vertices, 1)))
    if extra_vertex:                                # an unused vertex: dropped (drop_unused)
        p = np.vstack([p, [[5.0, 5.0, 5.0]]])
    return p, m.face_offsets.copy(), m.face_vertices.copy()


def test_a_hit_equals_a_fresh_mesh_and_shares_the_stencil():
    p, off, fv = _arrays()
    cache = TopologyCache()
    first = cache.mesh(p, off, fv)
    L1, _ = LAPLACIANS["pv_stable"](first)                 # builds the stencil and pv_stable's pattern
    q = p * 1.01 + 0.02
    hit = cache.mesh(q, off, fv)
    fresh = PolyMesh.from_csr(q, off, fv, drop_unused=True)
    assert (cache.hits, cache.misses) == (1, 1)
    assert hit.twin_stencil is first.twin_stencil
    for name in ("vertex_ids", "edges", "corner_twin", "corner_edge", "face_vertices"):
        np.testing.assert_array_equal(getattr(hit, name), getattr(fresh, name))
    np.testing.assert_array_equal(hit.vertices, fresh.vertices)
    np.testing.assert_array_equal(hit.vertex_areas, fresh.vertex_areas)
    for name in ("pv_stable", "pv", "aw11"):
        a, b = LAPLACIANS[name](hit)[0].toarray(), LAPLACIANS[name](fresh)[0].toarray()
        np.testing.assert_array_equal(a, b, err_msg=name)
    out_hit = dec.mean_curvature_flow(hit, None, dt=1.0, iterations=2)
    out_fresh = dec.mean_curvature_flow(fresh, None, dt=1.0, iterations=2)
    np.testing.assert_array_equal(out_hit, out_fresh)


def test_other_faces_or_vertex_counts_miss():
    p, off, fv = _arrays()
    cache = TopologyCache()
    cache.mesh(p, off, fv)
    other = fv.copy()
    other[off[0]:off[1]] = other[off[0]:off[1]][::-1]      # face 0 flipped: not the same topology
    with pytest.raises(MeshError):
        cache.mesh(p, off, other)
    cache.mesh(p[:-1], off, fv)                            # one input vertex fewer
    assert (cache.hits, cache.misses) == (0, 3)
    fv_before = fv.copy()
    mesh = cache.mesh(p, off, fv)
    fv[:] = fv[::-1]                                       # the caller reuses its array: no effect
    assert cache.mesh(p, off, fv_before).twin_stencil is mesh.twin_stencil
    assert cache.hits == 2


def test_bad_positions_give_the_errors_of_from_csr():
    p, off, fv = _arrays()
    cache = TopologyCache()
    cache.mesh(p, off, fv)
    for bad in (len(p) - 1, 3):                            # the unused vertex, then a used one
        q = p.copy()
        q[bad] = np.nan
        with pytest.raises(MeshError) as fresh:
            PolyMesh.from_csr(q, off, fv, drop_unused=True)
        with pytest.raises(MeshError) as hit:
            cache.mesh(q, off, fv)
        assert str(hit.value) == str(fresh.value) and hit.value.kind == fresh.value.kind == "non_finite"
    q = p.copy()
    face = fv[off[2]:off[3]]
    q[face] = q[face[0]]                                   # face 2 collapses to a point
    with pytest.raises(MeshError) as fresh:
        PolyMesh.from_csr(q, off, fv, drop_unused=True)
    with pytest.raises(MeshError) as hit:
        cache.mesh(q, off, fv)
    assert str(hit.value) == str(fresh.value) and hit.value.kind == fresh.value.kind == "zero_area"
    assert cache.hits == 1                                 # found, then refused by the area check


def test_face_arrays_that_equal_a_cached_mesh_but_are_not_integers_are_refused_as_by_from_csr():
    p, off, fv = _arrays()
    cache = TopologyCache()
    cache.mesh(p, off, fv)
    for bad_off, bad_fv in ((off, fv.astype(np.float64)), (off.astype(np.float64), fv)):
        with pytest.raises(MeshError) as fresh:
            PolyMesh.from_csr(p, bad_off, bad_fv, drop_unused=True)
        with pytest.raises(MeshError) as cached:
            cache.mesh(p, bad_off, bad_fv)
        assert str(cached.value) == str(fresh.value) and "must be integers" in str(fresh.value)
    assert (cache.hits, cache.misses) == (0, 1)


def test_the_oldest_meshes_are_forgotten_beyond_the_corner_budget():
    a, b = _arrays(4), _arrays(5)
    corners = len(a[2]) + len(b[2])
    cache = TopologyCache(max_corners=corners)
    cache.mesh(*a)
    cache.mesh(*b)
    assert len(cache) == 2
    cache.mesh(*_arrays(3))                                # over budget: a goes
    cache.mesh(*b)
    cache.mesh(*a)
    assert (cache.hits, cache.misses) == (1, 4)
    big = TopologyCache(max_corners=10)
    big.mesh(*a)
    assert len(big) == 0                                   # larger than the whole budget: not kept
    cache.clear()
    assert len(cache) == 0

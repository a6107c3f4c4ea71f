"""dec.parallel: results do not depend on the thread count; numpy's error state and exceptions
cross to the workers; nested use runs serially instead of deadlocking."""
import numpy as np
import pytest

import dec.mesh
import dec.parallel as parallel
from dec import PolyMesh, primitives
from dec.laplacians import LAPLACIANS
from dec.solvers import solve


@pytest.fixture
def threads(monkeypatch):
    def set_threads(n):
        monkeypatch.setattr(parallel, "THREADS", n)
    return set_threads


@pytest.mark.parametrize("kind", ["quads", "mixed polygons"])
def test_laplacian_and_solve_are_the_same_serial_and_threaded(threads, monkeypatch, kind):
    import dec.solvers as solvers
    import dec.assembly as assembly
    monkeypatch.setattr(solvers, "PARALLEL_MIN_NNZ", 1)     # split even these small systems
    monkeypatch.setattr(assembly, "PRODUCT_SPLIT_MIN_NNZ", 1)   # and their sparse products
    monkeypatch.setattr(assembly, "CHUNK", 64)               # and cut the faces into many chunks
    monkeypatch.setattr(dec.mesh, "EDGE_CHUNK", 64)
    m = primitives.cube_sphere(12) if kind == "quads" else primitives.polygon_torus(12, 9, jitter=0.1)
    rng = np.random.default_rng(0)
    p = m.vertices * (1 + 0.02 * rng.standard_normal((m.n_vertices, 1)))
    out = {}
    for n in (1, 2, 3):
        threads(n)
        mesh = PolyMesh.from_csr(p, m.face_offsets, m.face_vertices)    # topology, stencil, geometry
        L, _ = LAPLACIANS["pv_stable"](mesh)                            # all built under n threads
        A = (L * mesh.mean_edge_length ** 2).tocsr()
        A.setdiag(A.diagonal() + 1.0)
        st = mesh.twin_stencil
        out[n] = (L.toarray(), solve(A, mesh.vertices, rtol=1e-10, x0=mesh.vertices),
                  {k: v for k, v in vars(st).items() if isinstance(v, np.ndarray)},
                  mesh.edge_lengths, mesh.face_vector_areas)
    for n in (2, 3):
        np.testing.assert_array_equal(out[n][0], out[1][0])
        np.testing.assert_array_equal(out[n][1], out[1][1])
        assert out[n][2].keys() == out[1][2].keys()
        for k in out[1][2]:
            np.testing.assert_array_equal(out[n][2][k], out[1][2][k], err_msg=k)
        np.testing.assert_array_equal(out[n][3], out[1][3])
        np.testing.assert_array_equal(out[n][4], out[1][4])


def test_errstate_exceptions_and_nesting(threads):
    threads(2)

    def divide():
        return np.float64(1.0) / np.float64(0.0)

    with np.errstate(divide="raise"):
        with pytest.raises(FloatingPointError):
            parallel.run_all(divide, divide)
    with np.errstate(divide="ignore"):
        assert parallel.run_all(divide, lambda: 2) == [np.inf, 2]

    def outer(k):
        return sum(parallel.map_all(lambda j: k * j, range(4)))   # nested: serial in the worker
    assert parallel.map_all(outer, range(3)) == [0, 6, 12]


@pytest.mark.parametrize("n_threads", [1, 2])
def test_mesh_errors_keep_their_order_when_checks_run_side_by_side(threads, n_threads):
    """PolyMesh checks its edges and its face areas on two threads: a mesh failing both reports the
    edge error, as the serial order does; one failing only the area check reports that."""
    threads(n_threads)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [2, 0, 0], [3, 0, 0]], float)
    fan = [[0, 1, 2], [1, 0, 3], [0, 1, 4]]                       # edge 0-1 on three faces
    flat = [[1, 5, 6]]                                            # collinear: zero area
    with pytest.raises(dec.mesh.MeshError) as both:
        PolyMesh(v, fan + flat)
    assert both.value.kind == "non_manifold"
    with pytest.raises(dec.mesh.MeshError) as area:
        PolyMesh(v, [[0, 1, 2], flat[0]], drop_unused=True)
    assert area.value.kind == "zero_area"

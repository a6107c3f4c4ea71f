"""dec.parallel: results do not depend on the thread count; numpy's error state and exceptions
cross to the workers; nested use runs serially instead of deadlocking."""
import numpy as np
import pytest

import dec.parallel as parallel
from dec import primitives
from dec.laplacians import LAPLACIANS
from dec.solvers import solve


@pytest.fixture
def threads(monkeypatch):
    def set_threads(n):
        monkeypatch.setattr(parallel, "THREADS", n)
    return set_threads


def test_laplacian_and_solve_are_the_same_serial_and_threaded(threads, monkeypatch):
    import dec.solvers as solvers
    monkeypatch.setattr(solvers, "PARALLEL_MIN_NNZ", 1)     # split even this small system
    m = primitives.cube_sphere(12)
    m = m.with_vertices(m.vertices * (1 + 0.02 * np.random.default_rng(0).standard_normal((m.n_vertices, 1))))
    out = {}
    for n in (1, 2, 3):
        threads(n)
        mesh = m.with_vertices(m.vertices)                 # fresh geometry, built under n threads
        L, _ = LAPLACIANS["pv_stable"](mesh)
        A = (L * mesh.mean_edge_length ** 2).tocsr()
        A.setdiag(A.diagonal() + 1.0)
        out[n] = (L.toarray(), solve(A, mesh.vertices, rtol=1e-10, x0=mesh.vertices))
    for n in (2, 3):
        np.testing.assert_array_equal(out[n][0], out[1][0])
        np.testing.assert_array_equal(out[n][1], out[1][1])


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

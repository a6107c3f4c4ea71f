"""dec.assembly's row-block helpers: the same results as the whole-matrix operations."""
import numpy as np
import scipy.sparse as sp

import pytest

import dec.assembly as assembly
import dec.parallel as parallel


def _random_csr(n=300, density=0.05, seed=0):
    A = sp.random(n, n, density=density, random_state=seed, format="csr") + sp.identity(n, format="csr")
    A = sp.csr_matrix(A)
    A.data[::7] = 0.0                                       # explicit zeros stay stored
    return A


def test_scale_rows_equals_the_diagonal_product(monkeypatch):
    monkeypatch.setattr(assembly, "ROW_BLOCK", 17)          # many blocks, the last one short
    A = _random_csr()
    s = np.random.default_rng(1).uniform(0.5, 2.0, A.shape[0])
    expected = (sp.diags(s) @ A).toarray()
    out = assembly.scale_rows(A, s)
    assert out is A
    np.testing.assert_array_equal(A.toarray(), expected)


def test_diagonal_positions(monkeypatch):
    monkeypatch.setattr(assembly, "ROW_BLOCK", 17)
    A = _random_csr()
    pos = assembly.diagonal_positions(A)
    rows = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
    np.testing.assert_array_equal(rows[pos], np.arange(A.shape[0]))
    np.testing.assert_array_equal(A.indices[pos], np.arange(A.shape[0]))
    # a row without its diagonal entry, and one storing it twice: no positions
    B = A.tolil()
    B[40, 40] = 0.0
    B = B.tocsr()
    B.eliminate_zeros()
    assert assembly.diagonal_positions(B) is None
    C = sp.csr_matrix((np.ones(4), np.array([0, 0, 1, 2]), np.array([0, 2, 3, 4])), shape=(3, 3))
    assert assembly.diagonal_positions(C) is None


@pytest.mark.parametrize("threads", [2, 3])
def test_csr_product_split_by_rows_equals_the_whole_product(monkeypatch, threads):
    monkeypatch.setattr(assembly, "PRODUCT_SPLIT_MIN_NNZ", 1)
    monkeypatch.setattr(parallel, "THREADS", threads)
    A, B = _random_csr(seed=2), _random_csr(seed=3)
    C = assembly.csr_product(A, B)
    expected = A @ B
    C.sort_indices()
    expected.sort_indices()
    np.testing.assert_array_equal(C.indptr, expected.indptr)
    np.testing.assert_array_equal(C.indices, expected.indices)
    np.testing.assert_array_equal(C.data, expected.data)

"""Convergence of the operators against analytic forms (spec §7.2–§7.3).

Slopes are fitted over N = 16, 32, 64 and compared with the specification's independent baselines
(tests/spec_baselines.py) within ±0.3; finest-level errors within 15 %. A wrong coefficient or sign in
any operator turns its O(h^2) error into O(1) and fails both checks.
"""
from functools import lru_cache

import numpy as np
import pytest

from dec import validation as V

from spec_baselines import CURVED_FINEST, CURVED_SLOPES, FAMILIES, PLANE_FINEST, PLANE_SLOPES

TOL = 0.3


@lru_cache(maxsize=None)
def _study(fam):
    return V.convergence_study(V.PLANE_FAMILIES[fam], V.PLANE_CASES)


@pytest.fixture(scope="module", params=FAMILIES)
def plane_study(request):
    return request.param, _study(request.param)


@pytest.fixture(scope="module", params=list(V.CURVED_FAMILIES))
def curved_study(request):
    make, cases = V.CURVED_FAMILIES[request.param]
    return request.param, V.convergence_study(make, cases)


def test_plane_slopes_match_spec(plane_study):
    fam, study = plane_study
    j = FAMILIES.index(fam)
    off = {q: study["slopes"][q] for q in PLANE_SLOPES
           if np.max(np.abs(np.subtract(study["slopes"][q], PLANE_SLOPES[q][j]))) > TOL}
    assert not off, f"{fam}: slopes off the spec by more than {TOL}: {off}"


def test_plane_finest_errors_match_spec(plane_study):
    fam, study = plane_study
    for (f, q), ref in PLANE_FINEST.items():
        if f == fam:
            np.testing.assert_allclose(study["errors"][q][-1], ref, rtol=0.15, err_msg=f"{fam} {q}")


@pytest.mark.parametrize("fam", ["quad", "tri"])
def test_regular_meshes_are_second_order(fam):
    study = _study(fam)
    # on regular grids every operator is O(h^2) in the interior, except where the spec documents less
    # (triangles: 1^1 wedge and Delta_2 are first order)
    low = {"tri": {"β1∧γ1", "Δ2ω2"}}.get(fam, set())
    for q, (s_inf, s_l2) in study["slopes"].items():
        assert s_l2 > (0.6 if q in low else 1.6), (fam, q, s_l2)


@pytest.mark.parametrize("fam", ["quad jit 0.2", "hexquad"])
def test_jittered_plateaus_where_spec_documents_them(fam):
    study = _study(fam)
    s = study["slopes"]
    # first-order quantities still converge in L2 ...
    for q in ["α0∧β1", "α0∧ω2", "⋆α0", "⋆β1", "i_X β1", "i_X ω2", "L_X α0"]:
        assert s[q][1] > 0.7, (fam, q, s[q])
    # ... the second-order ones plateau or grow (pointwise inconsistency, spec §7.3)
    for q in ["δ2ω2", "Δ1β1", "Δ2ω2", "L_X β1"]:
        assert s[q][1] < 0.3, (fam, q, s[q])
    errs = study["errors"]["L_X β1"]
    assert errs[-1][1] > 0.5 * errs[0][1]            # L_X on 1-forms: L2 error not decreasing


def test_slightly_jittered_codifferential_plateau():
    study = V.convergence_study(V.PLANE_FAMILIES["quad jit 0.01"], V.PLANE_CASES[6:7])
    (linf, _), = [study["errors"]["δ1β1"][-1]]
    assert linf == pytest.approx(1.5e-2, rel=0.2)     # spec: plateau ≈ 1.5e-2


def test_curved_slopes_match_spec(curved_study):
    fam, study = curved_study
    for q, ref in CURVED_SLOPES[fam].items():
        if ref is None:                              # exact identities: i_X d alpha0 = 0, i_X Y = 0
            assert max(e for level in study["errors"][q] for e in level) < 1e-13, (fam, q)
        else:
            assert np.max(np.abs(np.subtract(study["slopes"][q], ref))) <= TOL, (fam, q, study["slopes"][q])
    for (f, q), ref in CURVED_FINEST.items():
        if f == fam:
            np.testing.assert_allclose(study["errors"][q][-1], ref, rtol=0.15)


def test_norms_on_known_errors():
    from dec import primitives as P
    m = P.grid(4)
    one = np.ones(m.n_vertices)
    assert V.error_norms(m, 0, one, 0 * one) == pytest.approx((1.0, 1.0))
    e = m.edge_lengths * 0.5
    assert V.error_norms(m, 1, e, 0 * e) == pytest.approx((0.5, 0.5))
    assert V.fit_slope([1, 0.5, 0.25], [1, 0.25, 0.0625]) == pytest.approx(2.0)
    dist = V.ring_distance_to_boundary(m)
    assert dist.max() == 2 and dist[m.boundary_vertices].max() == 0

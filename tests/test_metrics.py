"""RSSE by index and by assignment, and GOSPA (rfstudy.estimators.metrics)."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from rfstudy.estimators import metrics
from rfstudy.core.params import load

DEG = 180 / np.pi


def test_rsse_hand_computed():
    ta, td = np.radians([[0.0, 10.0]]), np.array([[10.0, 20.0]])
    ea, ed = np.radians([[1.0, 12.0]]), np.array([[13.0, 16.0]])
    r = metrics.rsse_by_index(ta, ea, td, ed)
    assert r.angle_deg == pytest.approx([np.sqrt(5.0)]) and r.distance_m == pytest.approx([5.0])
    assert metrics.rsse_by_index(ta[0], ea[0]).distance_m is None     # one block, angles only
    # swapped estimates: by index it is large, by assignment the hand-computed small value
    eas, eds = ea[:, ::-1], ed[:, ::-1]
    a = metrics.rsse_by_assignment(ta, eas, td, eds, eta=1e-3)
    assert a.angle_deg == pytest.approx([np.sqrt(5.0)]) and a.distance_m == pytest.approx([5.0])
    assert np.array_equal(a.assignment, [[1, 0]])
    assert metrics.rsse_by_index(ta, eas, td, eds).angle_deg[0] == pytest.approx(15.0)   # sqrt(12^2 + 9^2)


def test_assignment_is_permutation_invariant_and_optimal():
    rng = np.random.default_rng(0)
    B, Q, eta = 200, 5, 1e-3
    ta, td = rng.uniform(-1, 1, (B, Q)), rng.uniform(10, 50, (B, Q))
    ea, ed = ta + 0.1 * rng.standard_normal((B, Q)), td + 5 * rng.standard_normal((B, Q))
    a = metrics.rsse_by_assignment(ta, ea, td, ed, eta=eta)
    perm = rng.permuted(np.tile(np.arange(Q), (B, 1)), axis=1)
    b = metrics.rsse_by_assignment(ta, np.take_along_axis(ea, perm, 1), td, np.take_along_axis(ed, perm, 1), eta=eta)
    assert np.allclose(a.angle_deg, b.angle_deg) and np.allclose(a.distance_m, b.distance_m)
    # the joint loss of the assignment is the minimum over all Q! permutations (brute force)
    cost = metrics.pair_loss(ta, ea, td, ed, eta=eta)
    brute = np.min([cost[:, np.arange(Q), list(p)].sum(1) for p in itertools.permutations(range(Q))], axis=0)
    chosen = np.take_along_axis(cost, a.assignment[:, :, None], 2)[..., 0].sum(1)
    assert np.allclose(chosen, brute)
    assert np.allclose((a.angle_deg / DEG) ** 2 + eta * a.distance_m ** 2, brute)
    # never above the by-index value under the joint loss
    i = metrics.rsse_by_index(ta, ea, td, ed)
    assert np.all(chosen <= (i.angle_deg / DEG) ** 2 + eta * i.distance_m ** 2 + 1e-12)


def test_gospa_equals_assigned_rss_when_counts_match_below_cutoff():
    rng = np.random.default_rng(1)
    B, Q, eta, c = 100, 6, 1e-3, 10.0
    ta, td = rng.uniform(-1, 1, (B, Q)), rng.uniform(10, 50, (B, Q))
    ea, ed = ta + np.radians(0.5) * rng.standard_normal((B, Q)), td + 0.5 * rng.standard_normal((B, Q))
    g = metrics.gospa(ta, ea, td, ed, c=c, p=2, eta=eta)
    a = metrics.rsse_by_assignment(ta, ea, td, ed, eta=eta)
    rss = np.sqrt(a.angle_deg ** 2 + eta * DEG ** 2 * a.distance_m ** 2)   # the joint loss in degrees
    assert np.allclose(g.total, rss) and np.allclose(g.localisation, rss)
    assert np.all(g.missed == 0) and np.all(g.false == 0) and np.all(g.n_missed == 0)


def test_gospa_charges_half_cp_per_missed_and_false():
    c, p, eta = 10.0, 2, 1e-3
    ta, td = np.radians([[0.0, 20.0, -30.0]]), np.array([[10.0, 20.0, 30.0]])
    # estimate 0 exact, estimate 1 absent (NaN), estimate 2 beyond the cut-off (50 deg off)
    ea, ed = np.radians([[0.0, np.nan, 20.0]]), np.array([[10.0, np.nan, 30.0]])
    g = metrics.gospa(ta, ea, td, ed, c=c, p=p, eta=eta)
    # missed: targets 1 and 2; false: estimate 2
    assert g.n_missed[0] == 2 and g.n_false[0] == 1
    assert g.missed[0] ** p == pytest.approx(2 * c ** p / 2) and g.false[0] ** p == pytest.approx(c ** p / 2)
    assert g.total[0] ** p == pytest.approx(3 * c ** p / 2) and g.localisation[0] == pytest.approx(0.0)
    # one small error added to the assigned pair
    ea2 = np.radians([[1.0, np.nan, 20.0]])
    g2 = metrics.gospa(ta, ea2, td, ed, c=c, p=p, eta=eta)
    assert g2.total[0] ** 2 == pytest.approx(1.0 + 3 * c ** 2 / 2)
    # no estimates at all: Q c^p / 2
    none = np.full((1, 3), np.nan)
    assert metrics.gospa(ta, none, td, none, c=c, p=p, eta=eta).total[0] ** 2 == pytest.approx(3 * c ** 2 / 2)
    with pytest.raises(ValueError):
        metrics.gospa(ta, ea, td, ed, c=c, p=p, eta=eta, alpha=1)


def test_score_uses_the_profile_settings():
    P = load("ci")
    rng = np.random.default_rng(2)
    ta, td = rng.uniform(-1, 1, (7, 3)), rng.uniform(10, 50, (7, 3))
    s = metrics.score(ta, ta[:, ::-1], td, td[:, ::-1], P)
    assert tuple(s) == metrics.SCORE_COLUMNS
    assert all(v.shape == (7,) for v in s.values())
    assert np.allclose(s["rsse_angle_deg_assign"], 0) and np.allclose(s["gospa"], 0)
    assert not np.allclose(s["rsse_angle_deg_index"], 0)

"""Beam selection: eq:beam-score, top-M_s, equal power (rfstudy.estimators.beams)."""
import numpy as np
import pytest

from rfstudy.core import params as P
from rfstudy.sim.array import codebook_angles, dft_codebook, steering
from rfstudy.estimators.beams import BeamSelector, beam_scores, path_loss_weight, random_beams, top_beams
from rfstudy.sim.echo import equal_powers


def test_score_equals_hand_computation():
    # 4-antenna DFT codebook, K = 2 samples of Q = 2 targets
    n = 4
    C = dft_codebook(n)
    angles = np.array([[0.1, -0.7], [0.2, -0.6]])
    dist = np.array([[12.0, 30.0], [14.0, 28.0]])
    k = np.arange(n)
    hand = np.zeros(n)
    for s in range(n):
        for kk in range(2):
            for q in range(2):
                a = np.exp(1j * np.pi * k * np.sin(angles[kk, q])) / np.sqrt(n)
                hand[s] += dist[kk, q] ** 4 * abs(np.vdot(a, C[s])) ** 2 / 2   # vdot conjugates a: a^H v
    np.testing.assert_allclose(beam_scores(angles, dist, C), hand, rtol=1e-12)
    # "none" drops the d^4 weight
    hand_none = np.array([np.mean(np.sum(np.abs(steering(angles, n).conj() @ C[s]) ** 2, axis=1))
                          for s in range(n)])
    np.testing.assert_allclose(beam_scores(angles, dist, C, weight="none"), hand_none, rtol=1e-12)


def test_total_score_is_weight_sum():
    # orthonormal rows: sum over the full DFT codebook of |a^H v_s|^2 = ||a||^2 = 1 for any angle
    rng = np.random.default_rng(3)
    n = 16
    a = rng.uniform(-1, 1, (5, 3))
    d = rng.uniform(10, 50, (5, 3))
    s = beam_scores(a, d, dft_codebook(n))
    assert s.sum() == pytest.approx((d ** 4).sum(axis=1).mean(), rel=1e-10)


@pytest.mark.parametrize("n_s", [16, 32])
def test_targets_at_codebook_directions_select_those_beams(n_s):
    ca = codebook_angles(n_s)
    rng = np.random.default_rng(n_s)
    chosen = np.sort(rng.choice(np.flatnonzero(np.abs(ca) < np.pi / 3), size=4, replace=False))
    # unequal distances: the d^4 weight and orthogonality make every other beam score exactly ~0
    dist = rng.uniform(10, 50, size=4)
    p = P.load("ci", **{"system.n_tx": n_s, "system.n_rx": n_s, "system.codebook_size": n_s, "system.n_beams": 4})
    sel = BeamSelector(p)
    choice = sel.select(ca[chosen], dist)
    assert sorted(choice.beams.tolist()) == chosen.tolist()
    # best first: ordered by d^4
    assert choice.beams.tolist() == chosen[np.argsort(-dist)].tolist()
    np.testing.assert_allclose(choice.powers, p.tx_power_w / 4)
    assert choice.powers.sum() == pytest.approx(p.tx_power_w)


def test_d4_weight_compensates_path_loss():
    # one near and one far target in different beams, M_s = 1: without the weight the choice
    # would be a tie; the d^4 weight picks the far target's beam
    n = 8
    C = dft_codebook(n)
    ca = codebook_angles(n)
    s = beam_scores(ca[[2, 5]], np.array([10.0, 40.0]), C)
    assert top_beams(s, 1).tolist() == [5]
    assert path_loss_weight(np.array([2.0]), weight="d4")[0] == 16.0


def test_samples_average_and_options():
    C = dft_codebook(8)
    ca = codebook_angles(8)
    # K = 2 samples that disagree: the average of their scores
    s = beam_scores(np.array([[ca[1]], [ca[6]]]), np.array([[20.0], [20.0]]), C)
    np.testing.assert_allclose(s[[1, 6]], 20.0 ** 4 / 2, rtol=1e-9)
    with pytest.raises(ValueError, match="unknown beam-score weight"):
        beam_scores(ca[:1], np.ones(1), C, weight="d2")
    with pytest.raises(ValueError):
        top_beams(s, 9)
    ci = P.load("ci")
    np.testing.assert_allclose(equal_powers(ci, 4), [ci.tx_power_w / 4] * 4, rtol=1e-15)
    r = random_beams(4, 16, np.random.default_rng(0))
    assert len(set(r.tolist())) == 4 and r.min() >= 0 and r.max() < 16


def test_codebook_of_other_size_steers_with_the_array():
    p = P.load("ci", **{"system.codebook_size": 24})
    sel = BeamSelector(p)
    assert sel.codebook.shape == (24, p.system.n_tx)
    np.testing.assert_allclose(np.linalg.norm(sel.codebook, axis=1), 1.0)


def test_next_beams_follows_each_policy(ci_params):
    from rfstudy.core.types import Prediction, TargetState
    sel = BeamSelector(ci_params)
    pred = Prediction(np.array([[-0.3, 0.2, 0.5]]), np.array([[10.0, 20.0, 30.0]]))
    truth = TargetState(np.array([0.6, -0.5, 0.0]), np.array([15.0, 25.0, 35.0]))
    beams, scores = sel.next_beams("predicted", pred, truth, fixed=[0, 1], rng=None)
    np.testing.assert_array_equal(beams, sel.select(pred.angles, pred.distances).beams)
    np.testing.assert_array_equal(scores, sel.scores(pred.angles, pred.distances))
    np.testing.assert_array_equal(sel.next_beams("oracle", pred, truth, fixed=[0, 1], rng=None)[0],
                                  sel.select(truth.angles, truth.distances).beams)
    np.testing.assert_array_equal(sel.next_beams("fixed", pred, truth, fixed=[3, 1], rng=None)[0], [3, 1])
    r = sel.next_beams("random", pred, truth, fixed=[0], rng=np.random.default_rng(0))[0]
    assert len(set(r.tolist())) == sel.n_beams
    with pytest.raises(ValueError, match="unknown beam policy"):
        sel.next_beams("nope", pred, truth, fixed=[0], rng=None)


def test_score_over_point_scores_the_sample_mean_not_the_samples(ci_params):
    """beams.score_over: samples (the paper) averages eq:beam-score over the K samples; point
    scores the point estimate alone, so two spread-out samples light the beam between them."""
    from rfstudy.core.types import Prediction, TargetState
    spread = Prediction(np.array([[-0.6], [0.6]]), np.array([[20.0], [20.0]]))   # K = 2 samples of one target
    truth = TargetState(np.zeros(1), np.array([20.0]))
    on_samples = BeamSelector(ci_params)
    on_point = BeamSelector(ci_params.with_overrides(**{"beams.score_over": "point"}))
    _, s_samples = on_samples.next_beams("predicted", spread, truth, fixed=[0], rng=None)
    _, s_point = on_point.next_beams("predicted", spread, truth, fixed=[0], rng=None)
    np.testing.assert_allclose(s_samples, on_samples.scores(spread.angles, spread.distances))
    mean = spread.point()
    np.testing.assert_allclose(s_point, on_point.scores(mean.angles[None], mean.distances[None]))
    # the mean of +-0.6 rad is broadside: the point rule's best beam is the broadside one, the
    # samples' rule favours the beams towards the samples
    broadside = np.argmax(on_point.scores(np.zeros((1, 1)), np.array([[20.0]])))
    assert np.argmax(s_point) == broadside != np.argmax(s_samples)
    with pytest.raises(ValueError, match="score_over"):
        BeamSelector(ci_params.with_overrides(**{"beams.score_over": "nope"}))


def test_a_tie_within_rounding_goes_to_the_lower_index():
    """Scores equal up to the last bits of a product are a tie (beams.TIE_RTOL), broken by index,
    so the beams do not depend on a BLAS kernel's rounding; a real difference still ranks."""
    s = np.array([0.2, 1.0 - 3e-16, 0.5, 1.0, 0.5 + 1e-15])
    assert top_beams(s, 3).tolist() == [1, 3, 2]
    assert top_beams(s[::-1], 3).tolist() == [1, 3, 0]
    assert top_beams(np.array([1.0, 1.0 + 1e-6, 0.0]), 1).tolist() == [1]

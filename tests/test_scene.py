"""The scene simulator: sector, types, reflectivity, clutter power, seeding and checkpoints (issue 2)."""
import io

import numpy as np
import pytest
import torch

from rfstudy.sim import echo as E
from rfstudy.sim.array import dft_codebook
from rfstudy.sim.linkbudget import clutter_to_noise_db, target_snr_db
from rfstudy.core.params import load
from rfstudy.sim.scene import Scene, initial_beams, simulate_fixed_beams, split_types
from rfstudy.core.seeds import block_generators


@pytest.fixture(scope="module")
def paper():
    return load("paper")


def _spread_transmit(P, rng):
    beams = initial_beams(P)
    V = dft_codebook(P.system.codebook_size)[beams]
    return E.transmit(V, E.equal_powers(P), E.probing_symbols(beams.size, P.system.n_slots, rng))


@pytest.mark.parametrize("q,counts", [(9, (3, 3, 3)), (7, (3, 2, 2)), (5, (2, 2, 1)), (1, (1, 0, 0))])
def test_type_split_as_even_as_possible(paper, q, counts):
    types = Scene(paper, q, seed=0).types
    assert types.shape == (q,)
    assert tuple(int(np.sum(types == t)) for t in ("pedestrian", "car", "drone")) == counts
    np.testing.assert_array_equal(types, split_types(q))


def test_initial_state_grid_and_ranges(paper):
    s = Scene(paper, 6, seed=3)
    th = s.truth().angles
    np.testing.assert_allclose(np.diff(th), 2 * np.pi / 3 / 6, atol=1e-12)      # uniform grid
    assert np.all(np.abs(th) < np.pi / 3)
    assert np.all((s.distances >= 10.0) & (s.distances <= 50.0))
    assert s.block == 0


def test_targets_never_leave_the_sector(paper):
    s = Scene(paper, 9, seed=4)
    lo = hi = None
    tol = 1e-9
    for _ in range(3000):
        s.advance()
        th, d = s.angles, s.distances
        assert np.all(np.abs(th) <= np.pi / 3 + tol) and np.all((d >= 10 - tol) & (d <= 50 + tol))
        lo = d.min() if lo is None else min(lo, d.min())
        hi = d.max() if hi is None else max(hi, d.max())
    assert s.block == 3000
    assert lo < 12 and hi > 48                     # the targets do roam the whole annulus


def test_target_amplitude_scales_as_inverse_square_distance(paper):
    for offset_db in (0.0, 20.0):
        P = paper.with_overrides(**{"system.reflectivity_offset_db": offset_db})
        s = Scene(P, 9, seed=5)
        for _ in range(50):
            _, beta, _ = s.target_scatterers()
            # |beta| d^2 / A = 10^(offset/20) (lambda / 4 pi)^2 whatever d
            ratio = np.abs(beta) * s.distances ** 2 / 10 ** (s.amplitude_db / 20)
            np.testing.assert_allclose(ratio, 10 ** (offset_db / 20) * (P.wavelength / (4 * np.pi)) ** 2, rtol=1e-10)
            s.advance()
    # and the echo power of one target with everything else fixed falls as 1/d^4
    s = Scene(paper, 1, seed=0)
    g1 = s.target_scatterers()[1][0]
    s._pos = s._pos * 2.0                          # same angle, twice the distance
    g2 = s.target_scatterers()[1][0]
    assert abs(g2) / abs(g1) == pytest.approx(0.25, rel=1e-12)


def test_log_amplitude_stationary_spread(paper):
    s = Scene(paper, 300, seed=6)
    for _ in range(1000):
        s.advance()
    dev = s._amp_db - s._amp_nominal_db
    for t in ("pedestrian", "car", "drone"):
        x = dev[s.types == t]
        sigma = paper.scene.types[t].log_amp_std_db * np.sqrt(1 - 0.995 ** 2000)
        assert abs(x.std() / sigma - 1) < 4 / np.sqrt(2 * x.size)        # std of a sample std


def test_noise_and_clutter_power_match_profile(paper):
    # noise: sigma_r^2 per receive antenna per slot
    s = Scene(paper, seed=0)
    X = _spread_transmit(paper, np.random.default_rng(7))
    z = s.echo(X, rng=np.random.default_rng(8), targets=False, clutter=False)
    p = np.abs(z) ** 2
    assert abs(p.mean() - paper.noise_power_w) < 5 * paper.noise_power_w / np.sqrt(p.size)
    # clutter: mean over independent scenes of the received power per antenna per slot = -55 dBm
    for ref in ("block", "isotropic"):
        P = paper.with_overrides(**{"clutter.power_reference": ref})
        powers = []
        for seed in range(300):
            sc = Scene(P, 1, seed=seed)
            rng = np.random.default_rng([seed, 9])
            if ref == "block":
                Xs = _spread_transmit(P, rng)
            else:    # isotropic transmit: E[s s^H] = P_Tx / Nt I
                Xs = np.sqrt(P.tx_power_w / 32 / 2) * (rng.standard_normal((32, 64)) + 1j * rng.standard_normal((32, 64)))
            c = sc.echo(Xs, rng=None, targets=False, noise=False)
            powers.append(np.mean(np.abs(c) ** 2))
        powers = np.array(powers)
        target = 10 ** ((-55 - 30) / 10)
        assert abs(powers.mean() - target) < 4 * powers.std() / np.sqrt(powers.size), ref
    assert clutter_to_noise_db(paper) == pytest.approx(35.0)


def test_link_budget_known_values(paper):
    snr = target_snr_db(paper, [10.0, 50.0])
    np.testing.assert_allclose(snr, [-20.75, -48.71], atol=0.02)
    off = target_snr_db(paper.with_overrides(**{"system.reflectivity_offset_db": 40.0}), [10.0])
    assert off[0] == pytest.approx(snr[0] + 40.0)
    with pytest.raises(ValueError):
        target_snr_db(paper, [10.0], illumination="sideways")


def test_same_seed_identical_different_seed_differs():
    P = load("ci")
    a = simulate_fixed_beams(P, 6, seed=11)
    b = simulate_fixed_beams(P, 6, seed=11)
    c = simulate_fixed_beams(P, 6, seed=12)
    for k in ("echoes", "transmit", "angles", "distances", "beams", "powers"):
        np.testing.assert_array_equal(a[k], b[k])
    assert a["echoes"].shape == (6, 16, 16) and a["transmit"].shape == (6, 16, 16)
    assert a["angles"].shape == (6, 3) and list(a["types"]) == ["pedestrian", "car", "drone"]
    assert not np.array_equal(a["echoes"], c["echoes"])
    assert not np.array_equal(a["distances"], c["distances"])
    r1, r2 = block_generators(11, 0)
    assert r1.random() != r2.random()


def test_evolution_independent_of_beams_and_echo_calls(paper):
    s1, s2 = Scene(paper, seed=2), Scene(paper, seed=2)
    for l in range(20):
        X = _spread_transmit(paper, np.random.default_rng(l))
        s1.echo(X, rng=np.random.default_rng(100 + l))        # s2 is never asked for an echo
        s1.advance(); s2.advance()
    np.testing.assert_array_equal(s1.truth().angles, s2.truth().angles)
    for x, y in zip(s1.target_scatterers(), s2.target_scatterers()):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(s1.clutter_scatterers(X)[1], s2.clutter_scatterers(X)[1])


def test_state_dict_round_trip_continues_bit_identically(paper):
    s = Scene(paper, seed=9)
    for _ in range(10):
        s.advance()
    buf = io.BytesIO()
    torch.save(s.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    t = Scene(paper, seed=9)
    t.load_state_dict(state)
    assert t.block == 10
    X = _spread_transmit(paper, np.random.default_rng(0))
    for _ in range(30):
        s.advance(); t.advance()
    np.testing.assert_array_equal(s.echo(X, rng=np.random.default_rng(1)), t.echo(X, rng=np.random.default_rng(1)))
    np.testing.assert_array_equal(s.truth().distances, t.truth().distances)
    with pytest.raises(ValueError):
        Scene(paper, 5, seed=9).load_state_dict(state)


def test_initial_beams_and_unknown_options(paper):
    b = initial_beams(paper)
    assert b.size == 8 and np.unique(b).size == 8
    assert np.all(np.abs(np.arcsin(-1 + 2 * b / 32)) <= np.pi / 3)
    r = initial_beams(paper.with_overrides(**{"system.initial_beams": "random"}), np.random.default_rng(0))
    assert r.size == 8 and np.unique(r).size == 8
    with pytest.raises(ValueError):
        initial_beams(paper.with_overrides(**{"system.initial_beams": "random"}))
    with pytest.raises(ValueError):
        Scene(paper.with_overrides(**{"clutter.power_reference": "sometimes"}), seed=0)
    with pytest.raises(ValueError):
        simulate_fixed_beams(paper, 1, seed=0, beams="widest")


def test_simulate_block_is_transmit_then_echo_with_the_named_streams():
    """One block: symbols from [seed, 1, l], X = sum_m sqrt(P_m) v_m e_m, R from [seed, 2, l]."""
    from rfstudy.core import seeds
    from rfstudy.sim.array import codebook
    from rfstudy.sim.echo import equal_powers, probing_symbols, transmit
    from rfstudy.sim.scene import simulate_block

    P = load("ci")
    scene = Scene(P, seed=5)
    scene.advance()
    scene.advance()
    beams = initial_beams(P)
    blk = simulate_block(scene, beams, equal_powers(P), target_echo=True)
    sym = probing_symbols(beams.size, P.system.n_slots, seeds.stream(5, seeds.SYMBOLS, 2), P.system.symbols)
    X = transmit(codebook(P.system.codebook_size, P.system.n_tx)[beams], equal_powers(P), sym)
    np.testing.assert_array_equal(blk.transmit, X)
    np.testing.assert_array_equal(blk.echo, scene.echo(X, rng=seeds.stream(5, seeds.NOISE, 2)))
    np.testing.assert_array_equal(blk.target_echo, scene.echo(X, rng=None, clutter=False, noise=False))
    assert blk.block == 2 and np.array_equal(blk.truth.angles, scene.angles)
    obs = blk.observation(training=False)
    assert obs.truth is None and obs.block == 2 and np.array_equal(obs.echo, blk.echo)
    assert blk.observation(training=True).truth is blk.truth
    # the named streams are the literal ones the tables were made with
    assert (seeds.SYMBOLS, seeds.NOISE, seeds.RANDOM_BEAMS) == (1, 2, 3)
    a, b = seeds.block_generators(5, 2)
    assert a.random() == np.random.default_rng([5, 1, 2]).random()
    assert b.random() == np.random.default_rng([5, 2, 2]).random()


def test_the_block_walk_is_simulate_block_then_advance_and_resumes():
    """BlockWalk: block l under the beams steered for it (equal powers), then the scene at l+1;
    steering changes only the echo, never the scene; its state resumes the walk bit for bit."""
    from rfstudy.sim.echo import equal_powers
    from rfstudy.sim.scene import BlockWalk, simulate_block

    P = load("ci")
    walk, scene = BlockWalk(P, seed=4), Scene(P, seed=4)
    np.testing.assert_array_equal(walk.beams, initial_beams(P))
    other = np.array([1, 5, 9, 13])[: len(walk.beams)]
    for l in range(4):
        if l == 2:
            walk.steer(other)
        assert walk.block == l
        blk, nxt = walk.next(target_echo=l == 1)
        want = simulate_block(scene, walk.beams, equal_powers(P, walk.beams.size), target_echo=l == 1)
        np.testing.assert_array_equal(blk.echo, want.echo)
        np.testing.assert_array_equal(blk.beams, other if l >= 2 else initial_beams(P))
        assert (blk.target_echo is None) == (l != 1)
        scene.advance()
        np.testing.assert_array_equal(nxt.angles, scene.angles)
    state = walk.state_dict()
    again = BlockWalk(P, seed=4)
    again.load_state_dict(state)
    a, _ = walk.next()
    b, _ = again.next()
    np.testing.assert_array_equal(a.echo, b.echo)
    np.testing.assert_array_equal(a.beams, b.beams)

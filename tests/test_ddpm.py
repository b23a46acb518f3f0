"""The conditional DDPM: schedule, forward noising, loss, guided sampler (rfstudy.models.ddpm)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from rfstudy.models import generator, init_parameters_, train_epochs
from rfstudy.models.ddpm import Denoiser, Schedule, ddpm_loss, sample, sampler_flops


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def small_model(state_dim=6, cond_dim=4, seed=0):
    return init_parameters_(Denoiser(state_dim, cond_dim, hidden=32, n_levels=2, time_embed_dim=8), generator(seed))


def test_schedule_products_and_table_values():
    s = Schedule(200, tau_start=1e-4, tau_end=1e-2)
    tau = np.linspace(1e-4, 1e-2, 200)
    assert s.tau.dtype == torch.float32
    np.testing.assert_allclose(s.tau.numpy(), tau, rtol=1e-6)
    np.testing.assert_allclose(s.alpha_bar.numpy(), np.cumprod(1 - tau), rtol=1e-6)
    # alpha_bar_t = prod_{s<=t} alpha_s, step by step
    np.testing.assert_allclose(s.alpha_bar[1:].numpy() / s.alpha_bar[:-1].numpy(), s.alpha[1:].numpy(), rtol=1e-5)
    assert float(s.posterior_variance[0]) == 0.0                  # tilde tau_1 = 0
    assert np.all(s.posterior_variance[1:].numpy() < s.tau[1:].numpy())
    cx, ce, sig = s.reverse_coefficients("posterior")
    np.testing.assert_allclose(sig.numpy() ** 2, s.posterior_variance.numpy(), rtol=1e-5, atol=1e-12)
    with pytest.raises(ValueError, match="unknown reverse-step variance"):
        s.reverse_coefficients("fixed")


def test_q_sample_has_closed_form_mean_and_variance():
    s = Schedule(50, tau_start=1e-3, tau_end=5e-2)
    g = generator(3)
    n, t = 200_000, 30
    x0 = torch.tensor([1.5, -2.0, 0.3])
    eps = torch.randn((n, 3), generator=g)
    xt = s.q_sample(x0.expand(n, -1), torch.full((n,), t), eps).double()
    ab = float(np.prod(1 - np.linspace(1e-3, 5e-2, 50)[:t]))
    var = 1 - ab
    # the sample mean has std sqrt(var / n); the sample variance has std var sqrt(2 / n)
    np.testing.assert_array_less(np.abs(xt.mean(0).numpy() - np.sqrt(ab) * x0.numpy()), 5 * np.sqrt(var / n))
    np.testing.assert_array_less(np.abs(xt.var(0).numpy() - var), 5 * var * np.sqrt(2 / n))


def test_denoiser_any_q_and_loss_ignores_c_when_always_dropped():
    for q in (1, 4, 9):
        m = small_model(3 * q, 5)
        out = m(torch.zeros(7, 3 * q), torch.arange(1, 8), torch.zeros(7, 5))
        assert out.shape == (7, 3 * q)
    m, s = small_model(6, 4), Schedule(10, tau_start=1e-3, tau_end=0.1)
    x = torch.randn(16, 6, generator=generator(0))
    with torch.no_grad():
        l1 = ddpm_loss(m, s, x, torch.zeros(16, 4), p_drop=1.0, generator=generator(5))
        l2 = ddpm_loss(m, s, x, torch.randn(16, 4, generator=generator(1)) * 10, p_drop=1.0, generator=generator(5))
        l3 = ddpm_loss(m, s, x, torch.randn(16, 4, generator=generator(1)) * 10, p_drop=0.0, generator=generator(5))
    assert float(l1) == float(l2) != float(l3)
    with pytest.raises(ValueError):
        Denoiser(6, 4, hidden=2, n_levels=3, time_embed_dim=8)


def reference_guided(m, s, c, k, w, g, sigma="beta"):
    """Two separate forwards per step through Denoiser.forward: the textbook loop."""
    cx, ce, sg = s.reverse_coefficients(sigma)
    x = torch.randn((k, m.state_dim), generator=g)
    z = torch.randn((s.n_steps, k, m.state_dim), generator=g)
    z[0] = 0
    with torch.no_grad():
        for t in range(s.n_steps, 0, -1):
            tt = torch.full((k,), t)
            eps = (1 + w) * m(x, tt, c.expand(k, -1)) - w * m(x, tt, None)
            x = cx[t - 1] * (x - ce[t - 1] * eps) + sg[t - 1] * z[t - 1]
    return x


@pytest.mark.parametrize("sigma", ["beta", "posterior"])
def test_cfg_batching_equals_two_separate_passes(sigma):
    m, s = small_model(), Schedule(12, tau_start=1e-3, tau_end=0.2)
    with torch.no_grad():
        m.null_cond.normal_(generator=generator(9))               # a non-trivial null conditioner
    c = torch.randn(4, generator=generator(2))
    fast = sample(m, s, c, n_samples=9, guidance_weight=3.0, generator=generator(7), sigma=sigma)
    ref = reference_guided(m, s, c, 9, 3.0, generator(7), sigma)
    np.testing.assert_allclose(fast.numpy(), ref.numpy(), rtol=1e-4, atol=1e-5)


def test_w0_is_the_conditional_sampler():
    """One convention: w = 0 runs the conditional pass only (eq:ddpm_score at w = 0 by hand)."""
    from rfstudy.models.sampling import guide

    m, s = small_model(), Schedule(12, tau_start=1e-3, tau_end=0.2)
    c = torch.randn(4, generator=generator(2))
    cond = sample(m, s, c, n_samples=9, guidance_weight=0.0, generator=generator(7))
    ref = reference_guided(m, s, c, 9, 0.0, generator(7), "beta")
    np.testing.assert_allclose(cond.numpy(), ref.numpy(), rtol=1e-5, atol=1e-6)
    other = sample(m, s, c, n_samples=9, guidance_weight=2.0, generator=generator(7))
    assert not torch.allclose(other, cond, atol=1e-3)
    e, u = torch.randn(5, 3, generator=generator(1)), torch.randn(5, 3, generator=generator(2))
    torch.testing.assert_close(guide(e, u, 2.0), 3.0 * e - 2.0 * u)
    assert guide(e, None, 0.0) is e
    with pytest.raises(ValueError, match="unconditional"):
        guide(e, None, 1.0)
    assert sampler_flops(m, n_steps=12, n_samples=9, guided=True) > sampler_flops(m, n_steps=12, n_samples=9, guided=False)


def test_planned_rows_equal_the_plain_forward():
    """forward_planned_rows (each row its own x_t, row i G + j under conditioner j; the null
    conditioner appended to the plan) equals Denoiser.forward up to float rounding."""
    m = small_model(3, 5)
    with torch.no_grad():
        m.null_cond.normal_(generator=generator(4))
    g, k = 4, 6
    conds = torch.randn(g, 5, generator=generator(1))
    x = torch.randn(k * g, 3, generator=generator(2))
    with torch.inference_mode():
        plan = m.sampling_plan(10, torch.cat([conds, m.null_cond[None]]))
        for t in (1, 4, 10):
            tt = torch.full((k * g,), t)
            torch.testing.assert_close(m.forward_planned_rows(x, t, plan, n_conds=g), m(x, tt, conds.repeat(k, 1)),
                                       rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(m.forward_planned_rows(x, t, plan, first=g, n_conds=1), m(x, tt, None),
                                       rtol=1e-5, atol=1e-6)
        # a plan without the null conditioner: n_conds defaults to all of it
        plain = m.sampling_plan(10, conds)
        torch.testing.assert_close(m.forward_planned_rows(x, 3, plain), m(x, torch.full((k * g,), 3), conds.repeat(k, 1)),
                                   rtol=1e-5, atol=1e-6)


def test_ddpm_learns_a_known_conditional_gaussian():
    """Trained on x ~ N(A c, s^2 I), samples for held-out c have mean within 0.5 s of A c per
    coordinate and std within 35 % of s (the Monte-Carlo error of 4000 samples is 0.016 s; the
    rest is model error of a 3 s training run)."""
    g = generator(0)
    a = torch.tensor([[1.0, -0.5], [0.3, 0.8], [-0.7, 0.2]])
    s_true, n = 0.2, 4096
    c = torch.randn((n, 2), generator=g)
    x = c @ a.T + s_true * torch.randn((n, 3), generator=g)
    m = init_parameters_(Denoiser(3, 2, hidden=64, n_levels=2, time_embed_dim=16), generator(1))
    sch = Schedule(100, tau_start=1e-4, tau_end=0.05)
    opt = torch.optim.Adam(m.parameters(), lr=2e-3)
    hist = train_epochs(lambda xb, cb: ddpm_loss(m, sch, xb, cb, p_drop=0.1, generator=g), opt, [x, c],
                        epochs=60, batch_size=256, generator=g)
    assert hist[-1] < 0.5 * hist[0]
    for held_out in ([0.5, -1.0], [1.5, 0.5], [-1.0, -1.0]):
        ch = torch.tensor(held_out)
        draws = sample(m, sch, ch, n_samples=4000, guidance_weight=0.0, generator=g)
        np.testing.assert_array_less(np.abs(draws.mean(0).numpy() - (a @ ch).numpy()), 0.5 * s_true)
        np.testing.assert_array_less(np.abs(draws.std(0).numpy() / s_true - 1.0), 0.35)


# DDIM (ddpm.sampler = ddim, beyond the paper) ----------------------------------------------------
def test_ddim_with_eta_one_over_all_steps_is_the_posterior_ddpm_step():
    """Song et al. (2021): DDIM with eta = 1 on every step is the DDPM reverse step with the
    posterior variance tilde tau_t; the coefficients agree to float32 rounding."""
    import numpy as np

    from rfstudy.models.ddpm import Schedule
    from rfstudy.models.sampling import ddim_steps

    sch = Schedule(50, tau_start=1e-4, tau_end=1e-2)
    steps = ddim_steps(50, 0)
    assert steps == list(range(50, 0, -1))
    a_x, a_eps, sig = sch.ddim_coefficients(steps, eta=1.0)
    cx, ce, cs = sch.reverse_coefficients("posterior")
    rev = slice(None, None, -1)   # ddim coefficients run t = T..1, reverse_coefficients index t - 1
    np.testing.assert_allclose(a_x.numpy(), cx.numpy()[rev], rtol=1e-6)
    np.testing.assert_allclose(a_eps.numpy(), (-cx * ce).numpy()[rev], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(sig.numpy(), cs.numpy()[rev], rtol=1e-5, atol=1e-7)


def test_ddim_steps_and_sampler_options(ci_params):
    import pytest
    import torch

    from rfstudy.models.ddpm import Denoiser, Schedule, sample
    from rfstudy.models.sampling import ddim_steps
    from rfstudy.core.params import ParamsError, load
    from rfstudy.trackers.learned import DDPMTracker

    assert ddim_steps(50, 10) == [50, 45, 39, 34, 28, 23, 17, 12, 6, 1]
    assert ddim_steps(10, 1) == [1] and ddim_steps(1, 0) == [1]
    m = Denoiser(9, 5, hidden=16, n_levels=2, time_embed_dim=8)
    sch = Schedule(20, tau_start=1e-4, tau_end=1e-2)
    c = torch.zeros(5)
    g = lambda: torch.Generator().manual_seed(3)  # noqa: E731
    x_ddim = sample(m, sch, c, n_samples=6, guidance_weight=1.0, generator=g(), sampler="ddim", sample_steps=5)
    again = sample(m, sch, c, n_samples=6, guidance_weight=1.0, generator=g(), sampler="ddim", sample_steps=5)
    assert x_ddim.shape == (6, 9) and torch.equal(x_ddim, again)        # eta = 0: deterministic given x_T
    noisy = sample(m, sch, c, n_samples=6, guidance_weight=1.0, generator=g(), sampler="ddim", sample_steps=5, eta=1.0)
    assert not torch.equal(noisy, x_ddim)
    with pytest.raises(ValueError):
        sample(m, sch, c, n_samples=2, guidance_weight=1.0, generator=g(), sampler="euler")
    with pytest.raises(ParamsError, match="ddpm.sampler"):
        load("ci", **{"ddpm.sampler": "euler"})
    with pytest.raises(ParamsError, match="ddpm.sample_steps"):
        load("ci", **{"ddpm.sample_steps": 11})                         # ci: T_d = 10
    p = ci_params.with_overrides(**{"ddpm.sampler": "ddim", "ddpm.sample_steps": 3})
    tr = DDPMTracker(p, 3, seed=0)
    pred = tr.sample(torch.zeros(tr.cond_dim))
    assert pred.angles.shape == (p.ddpm.n_samples, 3)

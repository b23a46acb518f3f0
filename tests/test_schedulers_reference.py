"""The study's hand-written DDPM and DDIM schedulers (rfstudy.models.sampling) against the reference
implementation, diffusers' ``DDPMScheduler`` and ``DDIMScheduler`` (a test dependency, pinned in
environment.lock): the variance schedule, the reverse step of eq:reverese_DDPM with both variances,
the DDIM grid and the DDIM step, deterministic and stochastic. float32 in both; diffusers builds
its schedule in float32, the study in float64 (then float32), hence the tolerances.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from rfstudy.models.ddpm import Schedule
from rfstudy.models.sampling import DDIMScheduler, DDPMScheduler, ddim_steps

diffusers = pytest.importorskip("diffusers")

T, TAU = 50, (1e-4, 0.2)          # ddpm_plus's schedule (tau_end far above the paper's: a hard case)


def _reference(cls, **kw):
    return cls(num_train_timesteps=T, beta_start=TAU[0], beta_end=TAU[1], beta_schedule="linear",
               clip_sample=False, prediction_type="epsilon", **kw)


def test_the_variance_schedule_is_diffusers_linear_one():
    ours = Schedule(T, tau_start=TAU[0], tau_end=TAU[1])
    ref = _reference(diffusers.DDPMScheduler)
    np.testing.assert_allclose(ours.tau.numpy(), ref.betas.numpy(), rtol=1e-6)
    np.testing.assert_allclose(ours.alpha_bar.numpy(), ref.alphas_cumprod.numpy(), rtol=2e-5)


@pytest.mark.parametrize("sigma, variance_type", [("beta", "fixed_large"), ("posterior", "fixed_small")])
def test_the_ddpm_reverse_step_is_diffusers_step(sigma, variance_type):
    ours = DDPMScheduler(Schedule(T, tau_start=TAU[0], tau_end=TAU[1]), sigma=sigma)
    ref = _reference(diffusers.DDPMScheduler, variance_type=variance_type)
    ref.set_timesteps(T)
    assert [t - 1 for t in ours.timesteps] == ref.timesteps.tolist()      # t = T_d..1 is diffusers' T_d-1..0
    g = torch.Generator().manual_seed(0)
    x, eps = torch.randn((64, 3), generator=g), torch.randn((64, 3), generator=g)
    for j, t in enumerate(ours.timesteps):
        z = torch.randn((64, 3), generator=torch.Generator().manual_seed(t))     # the draw diffusers makes
        noise = torch.zeros((T, 64, 3))
        noise[t - 1] = z if t > 1 else 0.0
        got = ours.step(eps, j, x.clone(), noise)
        want = ref.step(eps, t - 1, x.clone(), generator=torch.Generator().manual_seed(t)).prev_sample
        np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-4, atol=2e-5, err_msg=f"t = {t}")


def test_the_ddim_grid_is_diffusers_linspace_grid_but_at_a_tie():
    """Both space S steps evenly over the T_d steps; diffusers rounds linspace(0, T_d - 1, S), the
    study linspace(1, T_d, S), so where a point falls on .5 NumPy's round-half-to-even picks the
    neighbours on the two grids (T_d = 50, S = 5: step 25 here, 24 there). Everywhere else the
    grids are the same."""
    ref = _reference(diffusers.DDIMScheduler, timestep_spacing="linspace", set_alpha_to_one=True)
    for s in (2, 5, 10, 25, 50):
        ref.set_timesteps(s)
        ours, theirs = np.array(ddim_steps(T, s)) - 1, ref.timesteps.numpy()
        tie = np.isclose(np.linspace(0, T - 1, s)[::-1] % 1, 0.5)
        assert np.array_equal(ours[~tie], theirs[~tie]) and np.all(np.abs(ours - theirs)[tie] <= 1), s


@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_the_ddim_step_is_diffusers_step(eta):
    # every step (S = T_d): diffusers takes the previous timestep as t - T_d // S, the study (as
    # the DDIM paper) as the next one of its grid; on the full grid the two are the same
    ours = DDIMScheduler(Schedule(T, tau_start=TAU[0], tau_end=TAU[1]), sample_steps=T, eta=eta)
    ref = _reference(diffusers.DDIMScheduler, timestep_spacing="linspace", set_alpha_to_one=True)
    ref.set_timesteps(T)
    g = torch.Generator().manual_seed(1)
    x, eps = torch.randn((64, 3), generator=g), torch.randn((64, 3), generator=g)
    noise = torch.randn((T, 64, 3), generator=g) if eta > 0 else None
    for j, t in enumerate(ours.timesteps):
        got = ours.step(eps, j, x.clone(), noise)
        want = ref.step(eps, t - 1, x.clone(), eta=eta,
                        variance_noise=None if noise is None else noise[j]).prev_sample
        np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-4, atol=2e-5, err_msg=f"t = {t}")

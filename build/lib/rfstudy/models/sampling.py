r"""The guided reverse process, once: a scheduler with a ``step``, the guidance of eq:ddpm_score,
and the one sampling loop every diffusion model of the study runs.

Shaped as diffusers' ``DDPMScheduler`` / ``DDIMScheduler`` and ``DDPMPipeline``: a scheduler owns
the timesteps of one sampling call, the noise it needs and the update x_t -> x_{t'}; the loop
(:func:`guided_sample`) owns the order of the random draws and asks a denoiser for the noise
estimates. Two schedulers:

* :class:`DDPMScheduler`: the paper's ancestral step of eq:reverese_DDPM over all T_d steps
  (``Schedule.step`` of :mod:`rfstudy.models.ddpm`);
* :class:`DDIMScheduler`: DDIM (Song et al. 2021, eq. 12) over S of the T_d steps, beyond the paper.

**Guidance convention** (:func:`guide`): a weight w >= 0 always; w = 0 is the conditional
sampler and skips the unconditional pass (:func:`needs_unconditional`), any other w runs both
passes on the same x_t and combines them as eps~ = (1 + w) eps(x_t, t, c) - w eps(x_t, t).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

SAMPLERS = ("ddpm", "ddim")   # ddpm.sampler: the paper's reverse process | DDIM (beyond the paper)


def needs_unconditional(guidance_weight: float) -> bool:
    """Whether guidance weight w needs the unconditional pass (every w but 0)."""
    return float(guidance_weight) != 0.0


def guide(eps_c: torch.Tensor, eps_u: torch.Tensor | None, guidance_weight: float) -> torch.Tensor:
    r"""Classifier-free guidance, eq:ddpm_score:
    :math:`\tilde\varepsilon = (1+w)\,\varepsilon_\psi(\mathbf x_t,t,\mathbf c) - w\,\varepsilon_\psi(\mathbf x_t,t)`.
    ``eps_u`` is None exactly when w = 0 (then eps~ is ``eps_c``). Returns a new tensor."""
    w = float(guidance_weight)
    if eps_u is None:
        if needs_unconditional(w):
            raise ValueError(f"guidance weight {w} needs the unconditional noise estimate")
        return eps_c
    return eps_c.mul(1.0 + w).sub_(eps_u, alpha=w)


def ddim_steps(n_steps: int, sample_steps: int = 0) -> list[int]:
    """The S = ``sample_steps`` DDIM steps (0: all T_d), evenly spaced in T_d..1, descending, with
    T_d and 1 always included (so S >= 2 unless T_d = 1)."""
    n = int(n_steps)
    s = n if not sample_steps else max(1, min(int(sample_steps), n))
    ts = np.unique(np.round(np.linspace(1, n, s)).astype(int))
    return [int(t) for t in ts[::-1]]


class DDPMScheduler:
    """The paper's reverse process: t = T_d..1, one z ~ N(0, I) per step (z = 0 at t = 1),
    eq:reverese_DDPM with sigma_t^2 = tau_t (``beta``) or the posterior variance (``posterior``)."""

    def __init__(self, schedule, *, sigma: str = "beta"):
        schedule.reverse_coefficients(sigma)                       # validates sigma
        self.schedule, self.sigma = schedule, sigma
        self.timesteps = list(range(schedule.n_steps, 0, -1))

    def noise(self, shape, generator: torch.Generator, device) -> torch.Tensor:
        """Every step's z, drawn at once after x_T: ``(T_d, *shape)``, z of step t at t - 1."""
        return torch.randn((self.schedule.n_steps, *shape), generator=generator, device=device)

    def step(self, eps: torch.Tensor, j: int, x: torch.Tensor, noise: torch.Tensor | None) -> torch.Tensor:
        t = self.timesteps[j]
        return self.schedule.step(eps, t, x, None if noise is None else noise[t - 1], sigma=self.sigma)


class DDIMScheduler:
    """DDIM over ``sample_steps`` of the T_d steps (0: all) with stochasticity ``eta`` (0: the
    deterministic sampler, no noise drawn after x_T)."""

    def __init__(self, schedule, *, sample_steps: int = 0, eta: float = 0.0):
        self.schedule, self.eta = schedule, float(eta)
        self.timesteps = ddim_steps(schedule.n_steps, sample_steps)
        self.a_x, self.a_eps, self.sig = schedule.ddim_coefficients(self.timesteps, self.eta)

    def noise(self, shape, generator: torch.Generator, device) -> torch.Tensor | None:
        if self.eta <= 0:
            return None
        return torch.randn((len(self.timesteps), *shape), generator=generator, device=device)

    def step(self, eps: torch.Tensor, j: int, x: torch.Tensor, noise: torch.Tensor | None) -> torch.Tensor:
        x = x.mul(self.a_x[j]).add_(eps, alpha=float(self.a_eps[j]))
        if noise is not None:
            x = x.add_(noise[j] * self.sig[j])
        return x


def make_scheduler(schedule, sampler: str = "ddpm", *, sigma: str = "beta", sample_steps: int = 0,
                   eta: float = 0.0) -> DDPMScheduler | DDIMScheduler:
    """The scheduler named ``sampler`` (:data:`SAMPLERS`)."""
    if sampler not in SAMPLERS:
        raise ValueError(f"unknown sampler {sampler!r}; known: {SAMPLERS}")
    if sampler == "ddim":
        return DDIMScheduler(schedule, sample_steps=sample_steps, eta=eta)
    return DDPMScheduler(schedule, sigma=sigma)


#: ``denoise(x_t, t, unconditional)`` -> (eps(x_t, t, c), eps(x_t, t) or None)
Denoise = Callable[[torch.Tensor, int, bool], tuple[torch.Tensor, torch.Tensor | None]]


@torch.inference_mode()
def guided_sample(denoise: Denoise, scheduler, shape, *, guidance_weight: float, generator: torch.Generator,
                  device) -> torch.Tensor:
    r"""Draw x_0 of ``shape`` by the guided reverse process (Algorithm 1 lines 9-13):
    x_T ~ N(0, I), then the scheduler's noise (both from ``generator``, in that order), then for
    each of the scheduler's timesteps the noise estimates of ``denoise`` on the same x_t, the
    guided score :func:`guide` and the scheduler's ``step``."""
    unconditional = needs_unconditional(guidance_weight)
    x = torch.randn(tuple(shape), generator=generator, device=device)          # x_T ~ N(0, I)
    z = scheduler.noise(tuple(shape), generator, device)
    for j, t in enumerate(scheduler.timesteps):
        eps_c, eps_u = denoise(x, t, unconditional)
        x = scheduler.step(guide(eps_c, eps_u, guidance_weight), j, x, z)
    return x

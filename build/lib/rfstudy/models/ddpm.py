r"""The conditional DDPM with classifier-free guidance of Section II-A / III (Algorithm 1).

- :class:`Schedule`: the linear variance schedule tau_t, alpha_t = 1 - tau_t and
  alpha_bar_t = prod_{s<=t} alpha_s (computed in float64, stored float32), and the forward
  noising q(x_t | x_0) = N(sqrt(alpha_bar_t) x_0, (1 - alpha_bar_t) I).
- :class:`Denoiser`: the U-Net-style MLP eps_psi(x_t, t, c) for a state of size 3Q.
- :func:`ddpm_loss`: L_simple of eq:ddpm_loss_cf with the conditioner dropped (replaced by a
  learned null conditioner) with probability p_drop.
- :func:`sample`: the paper's guided sampler: the network's fast path
  :meth:`Denoiser.forward_planned` (all K samples, the conditional and unconditional passes in one
  batched forward) inside the one sampling loop of :mod:`rfstudy.models.sampling` (its schedulers
  and eq:ddpm_score).

Steps are numbered t = 1..T_d as in the paper; tensors indexed by step store step t at t - 1.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from rfstudy.models.sampling import SAMPLERS, guided_sample, make_scheduler, needs_unconditional  # noqa: F401

SIGMAS = ("beta", "posterior")


# 1. Schedule ------------------------------------------------------------------------------------
class Schedule:
    r"""Linear variance schedule of Table I and the closed forms of the forward process.

    .. math:: \tau_t = \tau_{\rm start} + (t-1)\frac{\tau_{\rm end}-\tau_{\rm start}}{T_d-1},\quad
              \alpha_t = 1-\tau_t,\quad \bar\alpha_t = \prod_{s=1}^t \alpha_s

    Computed in float64, stored as float32 tensors on ``device``; ``tau[t-1]`` is tau_t.
    """

    def __init__(self, n_steps: int, *, tau_start: float, tau_end: float,
                 device: torch.device | str = "cpu"):
        if n_steps < 1:
            raise ValueError(f"T_d must be at least 1, got {n_steps}")
        self.n_steps = int(n_steps)
        tau = np.linspace(tau_start, tau_end, self.n_steps, dtype=np.float64)
        alpha = 1.0 - tau
        alpha_bar = np.cumprod(alpha)
        alpha_bar_prev = np.concatenate([[1.0], alpha_bar[:-1]])            # alpha_bar_0 = 1
        posterior = (1.0 - alpha_bar_prev) / (1.0 - alpha_bar) * tau        # tilde tau_t
        self._f64 = {"tau": tau, "alpha": alpha, "alpha_bar": alpha_bar, "posterior": posterior}
        as32 = lambda a: torch.as_tensor(a, dtype=torch.float32, device=device)  # noqa: E731
        self.tau, self.alpha, self.alpha_bar = as32(tau), as32(alpha), as32(alpha_bar)
        self.posterior_variance = as32(posterior)
        self._reverse: dict[str, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}
        self.sqrt_alpha_bar = as32(np.sqrt(alpha_bar))
        self.sqrt_one_minus_alpha_bar = as32(np.sqrt(1.0 - alpha_bar))
        self.device = torch.device(device)

    @classmethod
    def from_params(cls, params, *, device="cpu") -> "Schedule":
        d = params.ddpm
        return cls(d.n_steps, tau_start=d.tau_start, tau_end=d.tau_end, device=device)

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        r"""x_t = sqrt(alpha_bar_t) x_0 + sqrt(1 - alpha_bar_t) eps, a draw of q(x_t | x_0); t in 1..T_d."""
        i = t.long() - 1
        return self.sqrt_alpha_bar[i, None] * x0 + self.sqrt_one_minus_alpha_bar[i, None] * eps

    def reverse_coefficients(self, sigma: str = "beta") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        r"""(1/sqrt(alpha_t), tau_t/sqrt(1 - alpha_bar_t), sigma_t) of eq:reverese_DDPM, in float64
        then float32. ``sigma``: ``beta`` (sigma_t^2 = tau_t) or ``posterior`` (tilde tau_t)."""
        if sigma not in SIGMAS:
            raise ValueError(f"unknown reverse-step variance {sigma!r}; known: {SIGMAS}")
        if sigma not in self._reverse:
            f = self._f64
            var = f["tau"] if sigma == "beta" else f["posterior"]
            as32 = lambda a: torch.as_tensor(a, dtype=torch.float32, device=self.device)  # noqa: E731
            self._reverse[sigma] = (as32(1.0 / np.sqrt(f["alpha"])), as32(f["tau"] / np.sqrt(1.0 - f["alpha_bar"])),
                                    as32(np.sqrt(var)))
        return self._reverse[sigma]

    def step(self, eps: torch.Tensor, t: int, x: torch.Tensor, z: torch.Tensor | None = None, *,
             sigma: str = "beta") -> torch.Tensor:
        r"""One reverse step x_t -> x_{t-1} of eq:reverese_DDPM (Ho et al. 2020, Algorithm 2, line 4):

        .. math:: \mathbf x_{t-1} = \frac{1}{\sqrt{\alpha_t}}\Big(\mathbf x_t
                  - \frac{\tau_t}{\sqrt{1-\bar\alpha_t}}\tilde\varepsilon\Big) + \sigma_t\mathbf z

        ``eps`` is the (guided) noise estimate of eq:ddpm_score, ``t`` in T_d..1, ``z ~ N(0, I)``
        (unscaled; ignored at t = 1, where z = 0). ``sigma``: ``beta`` | ``posterior``. Returns a
        new tensor; ``x`` is not modified.
        """
        coef_x, coef_eps, sig = self.reverse_coefficients(sigma)
        i = int(t) - 1
        x = (x - coef_eps[i] * eps).mul_(coef_x[i])            # (x_t - tau_t / sqrt(1 - abar_t) eps) / sqrt(alpha_t)
        if z is not None and t > 1:
            x = x.add_(z * sig[i])                               # + sigma_t z
        return x

    def ddim_coefficients(self, steps, eta: float = 0.0) -> tuple[torch.Tensor, ...]:
        r"""Per-step coefficients of :meth:`ddim_step` along ``steps`` (descending, in T_d..1), in
        float64 then float32: for step j from t = steps[j] to t' = steps[j+1] (t' = 0 after the
        last, with alpha_bar_0 = 1)

        .. math:: \hat{\mathbf x}_0 = \frac{\mathbf x_t - \sqrt{1-\bar\alpha_t}\,\tilde\varepsilon}{\sqrt{\bar\alpha_t}},\quad
                  \mathbf x_{t'} = \sqrt{\bar\alpha_{t'}}\,\hat{\mathbf x}_0
                  + \sqrt{1-\bar\alpha_{t'}-\sigma_j^2}\,\tilde\varepsilon + \sigma_j \mathbf z,\quad
                  \sigma_j = \eta\sqrt{\tfrac{1-\bar\alpha_{t'}}{1-\bar\alpha_t}}\sqrt{1-\tfrac{\bar\alpha_t}{\bar\alpha_{t'}}}

        (Song et al. 2021, eq. 12). Returns ``(a_x, a_eps, sigma)``, each ``(S,)``, with
        x_{t'} = a_x x_t + a_eps eps~ + sigma z.
        """
        ts = np.asarray(list(steps), dtype=int)
        ab = self._f64["alpha_bar"]
        ab_t = ab[ts - 1]
        ab_n = np.concatenate([ab[ts[1:] - 1], [1.0]])
        sig = float(eta) * np.sqrt((1.0 - ab_n) / (1.0 - ab_t)) * np.sqrt(np.maximum(1.0 - ab_t / ab_n, 0.0))
        a_x = np.sqrt(ab_n / ab_t)
        a_eps = np.sqrt(np.maximum(1.0 - ab_n - sig ** 2, 0.0)) - np.sqrt(ab_n) * np.sqrt(1.0 - ab_t) / np.sqrt(ab_t)
        as32 = lambda a: torch.as_tensor(a, dtype=torch.float32, device=self.device)  # noqa: E731
        return as32(a_x), as32(a_eps), as32(sig)


# 2. Denoiser ------------------------------------------------------------------------------------
def sinusoidal_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Transformer-style sinusoidal embedding of the diffusion step ``t`` ``(B,)`` -> ``(B, dim)``."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / max(half, 1))
    args = t.float()[:, None] * freqs[None]
    emb = torch.cat([torch.sin(args), torch.cos(args)], dim=-1)
    return F.pad(emb, (0, dim - 2 * half))


class Denoiser(nn.Module):
    r"""U-Net-style MLP noise predictor :math:`\varepsilon_\psi(\mathbf x_t, t, \mathbf c)`.

    Down path widths ``hidden, hidden/2, ..., hidden/2^(n_levels-1)``, a middle layer, and an up
    path whose layer i takes ``[h, skip_i]`` (the skip connection from down layer i). Each layer is
    ``h <- SiLU(W h + P_l e)`` where ``e = MLP_t(sinusoid(t)) + MLP_c(c)`` is the time + conditioner
    embedding and ``P_l`` its per-level projection, so t and c are injected at every level. The
    conditioner is dropped by replacing it with the learned null conditioner ``null_cond``.
    Works for any state size ``3Q``.
    """

    def __init__(self, state_dim: int, cond_dim: int, *, hidden: int, n_levels: int, time_embed_dim: int):
        super().__init__()
        if n_levels < 1 or hidden // 2 ** (n_levels - 1) < 1:
            raise ValueError(f"hidden = {hidden} is too small for {n_levels} levels")
        self.state_dim, self.cond_dim, self.time_embed_dim = int(state_dim), int(cond_dim), int(time_embed_dim)
        widths = [hidden // 2 ** i for i in range(n_levels)]
        self.widths = widths
        emb = hidden
        self.time_mlp = nn.Sequential(nn.Linear(time_embed_dim, emb), nn.SiLU(), nn.Linear(emb, emb))
        self.cond_mlp = nn.Sequential(nn.Linear(cond_dim, emb), nn.SiLU(), nn.Linear(emb, emb))
        self.null_cond = nn.Parameter(torch.zeros(cond_dim))           # learned null conditioner
        ins = [state_dim] + widths[:-1]
        self.down = nn.ModuleList(nn.Linear(i, o) for i, o in zip(ins, widths))
        self.mid = nn.Linear(widths[-1], widths[-1])
        # up layer i: [h, skip_i] -> widths[i-1] (widths[0] for i = 0)
        up_out = [widths[max(i - 1, 0)] for i in range(n_levels)]
        up_in = [(up_out[i + 1] if i + 1 < n_levels else widths[-1]) + widths[i] for i in range(n_levels)]
        self.up = nn.ModuleList(nn.Linear(i, o) for i, o in zip(up_in, up_out))
        self.inject = nn.ModuleList(nn.Linear(emb, w, bias=False) for w in widths + [widths[-1]] + up_out)
        self.out = nn.Linear(widths[0], state_dim)

    def embedding(self, t: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return self.time_mlp(sinusoidal_embedding(t, self.time_embed_dim)) + self.cond_mlp(c)

    def forward(self, x: torch.Tensor, t: torch.Tensor, c: torch.Tensor | None,
                drop: torch.Tensor | None = None) -> torch.Tensor:
        """eps_psi(x_t, t, c); ``c = None`` is the unconditional eps_psi(x_t, t); ``drop`` ``(B,)``
        bool replaces the conditioner of those rows by the null conditioner."""
        null = self.null_cond.expand(x.shape[0], -1)
        if c is None:
            c = null
        elif drop is not None:
            c = torch.where(drop[:, None], null, c)
        e = self.embedding(t, c)
        n = len(self.down)
        h, skips = x, []
        for lin, inj in zip(self.down, self.inject[:n]):
            h = F.silu(lin(h) + inj(e))
            skips.append(h)
        h = F.silu(self.mid(h) + self.inject[n](e))
        for i in reversed(range(n)):
            h = F.silu(self.up[i](torch.cat([h, skips[i]], dim=-1)) + self.inject[n + 1 + i](e))
        return self.out(h)

    # The sampler's fast path: :meth:`forward` for every step of one sampling call ------------------
    def sampling_plan(self, n_steps: int, conds: torch.Tensor) -> "SamplingPlan":
        """Precompute for :meth:`forward_planned` what is shared by the T_d steps of one sampling
        call with the G conditioners ``conds`` ``(G, d_c)`` (c and the null conditioner):

        * per-level biases ``b_l + P_l e(t, c)`` for every step and conditioner, ``(T_d, G, w_l)``:
          the conditioner does not change over the steps and t is shared by all samples, so the
          embedding MLPs and projections run once per call (e = e_t + e_c and P_l is linear);
        * the transposed weights, with each up layer's weight split into its h and skip parts so
          that no concatenation is needed.
        """
        steps = torch.arange(1, int(n_steps) + 1, device=conds.device)
        e_t = self.time_mlp(sinusoidal_embedding(steps, self.time_embed_dim))     # (T_d, E)
        e_c = self.cond_mlp(conds)                                                 # (G, E)
        n = len(self.down)
        layers = list(self.down) + [self.mid] + [self.up[i] for i in reversed(range(n))]
        injects = list(self.inject[:n + 1]) + [self.inject[n + 1 + i] for i in reversed(range(n))]
        tables = []
        for lin, inj in zip(layers, injects):
            pt = e_t @ inj.weight.t() + lin.bias                                   # (T_d, w)
            pc = e_c @ inj.weight.t()                                              # (G, w)
            tables.append((pt[:, None, :] + pc[None, :, :]).contiguous())         # (T_d, G, w)
        w_up = []
        for i in reversed(range(n)):
            wt = self.up[i].weight.t()
            h_in = wt.shape[0] - self.widths[i]
            w_up.append((wt[:h_in], wt[h_in:], i))
        return SamplingPlan(tables, [lin.weight.t() for lin in self.down], self.mid.weight.t(), w_up,
                            self.out.weight.t(), self.out.bias, int(conds.shape[0]))

    def forward_planned(self, x: torch.Tensor, t: int, plan: "SamplingPlan") -> torch.Tensor:
        """:meth:`forward` at step ``t`` for the K rows of ``x`` ``(K, 3Q)`` under each of the
        plan's G conditioners at once: ``(G K, 3Q)``, rows g K .. (g+1) K - 1 for conditioner g.
        The first layer acts on x_t once, shared by every conditioner."""
        i, n, g, k = int(t) - 1, len(self.down), plan.n_conds, x.shape[0]
        tables = plan.tables
        h = torch.mm(x, plan.w_down[0]).unsqueeze(0).add(tables[0][i][:, None, :])    # (G, K, w0)
        h = F.silu(h, inplace=True).reshape(g * k, -1)
        skips = [h]
        for lvl in range(1, n):
            h = torch.mm(h, plan.w_down[lvl]).view(g, k, -1).add_(tables[lvl][i][:, None, :])
            h = F.silu(h, inplace=True).view(g * k, -1)
            skips.append(h)
        h = torch.mm(h, plan.w_mid).view(g, k, -1).add_(tables[n][i][:, None, :])
        h = F.silu(h, inplace=True).view(g * k, -1)
        for j, (wa, wb, lvl) in enumerate(plan.w_up):
            h = torch.mm(h, wa).addmm_(skips[lvl], wb).view(g, k, -1).add_(tables[n + 1 + j][i][:, None, :])
            h = F.silu(h, inplace=True).view(g * k, -1)
        return torch.addmm(plan.b_out, h, plan.w_out)                                # (G K, 3Q)

    def forward_planned_rows(self, x: torch.Tensor, t: int, plan: "SamplingPlan", *, first: int = 0,
                             n_conds: int | None = None) -> torch.Tensor:
        """:meth:`forward` at step ``t`` for rows that each carry their own x_t: row i G + j of
        ``x`` ``(K G, d)`` under the plan's conditioner ``first + j`` (G = ``n_conds``, default
        all of the plan's; ``first=G, n_conds=1`` puts every row under conditioner G, e.g. the
        null conditioner appended to the plan). The per-target sampler of ``ddpm_plus``."""
        i, n = int(t) - 1, len(self.down)
        g = plan.n_conds - first if n_conds is None else int(n_conds)
        k = x.shape[0] // g
        tables = [tab[i][first:first + g] for tab in plan.tables]                      # (G, w) per level

        def layer(h, lvl):
            return F.silu(h.view(k, g, -1).add_(tables[lvl]), inplace=True).view(k * g, -1)

        h = layer(torch.mm(x, plan.w_down[0]), 0)
        skips = [h]
        for lvl in range(1, n):
            h = layer(torch.mm(h, plan.w_down[lvl]), lvl)
            skips.append(h)
        h = layer(torch.mm(h, plan.w_mid), n)
        for j, (wa, wb, lvl) in enumerate(plan.w_up):
            h = layer(torch.mm(h, wa).addmm_(skips[lvl], wb), n + 1 + j)
        return torch.addmm(plan.b_out, h, plan.w_out)                                # (K G, d)


class SamplingPlan(NamedTuple):
    """What :meth:`Denoiser.sampling_plan` precomputes for one sampling call."""

    tables: list            # per level (T_d, G, w_l): b_l + P_l e(t, c)
    w_down: list            # transposed down-path weights
    w_mid: torch.Tensor
    w_up: list              # (W_h, W_skip, level) per up layer, in evaluation order
    w_out: torch.Tensor
    b_out: torch.Tensor
    n_conds: int            # G


def build_denoiser(params, n_targets: int, cond_dim: int) -> Denoiser:
    d = params.ddpm
    return Denoiser(3 * n_targets, cond_dim, hidden=d.hidden, n_levels=d.n_levels, time_embed_dim=d.time_embed_dim)


# 3. Training loss -------------------------------------------------------------------------------
def ddpm_loss(model: Denoiser, schedule: Schedule, x0: torch.Tensor, c: torch.Tensor, *,
              p_drop: float, generator: torch.Generator) -> torch.Tensor:
    r"""L_simple of eq:ddpm_loss_cf on a minibatch, with classifier-free conditioner dropping.

    .. math:: \mathbb E\,\|\boldsymbol\epsilon - \varepsilon_\psi(\sqrt{\bar\alpha_t}\mathbf x
              + \sqrt{1-\bar\alpha_t}\boldsymbol\epsilon, t; \mathbf c)\|^2

    t ~ U{1..T_d}, eps ~ N(0, I), and c -> null with probability p_drop. The squared norm is
    averaged over the 3Q coordinates too (a constant factor).
    """
    b, dev = x0.shape[0], x0.device
    t = torch.randint(1, schedule.n_steps + 1, (b,), generator=generator, device=dev)  # t ~ U{1..T_d}
    eps = torch.randn(x0.shape, generator=generator, device=dev)                      # eps ~ N(0, I)
    drop = torch.rand((b,), generator=generator, device=dev) < p_drop                 # drop c w.p. p_drop
    x_t = schedule.q_sample(x0, t, eps)
    return F.mse_loss(model(x_t, t, c, drop=drop), eps)


# 4. Guided sampler ------------------------------------------------------------------------------
def sample(model: Denoiser, schedule: Schedule, c: torch.Tensor, *, n_samples: int, guidance_weight: float,
           generator: torch.Generator, sigma: str = "beta", sampler: str = "ddpm", sample_steps: int = 0,
           eta: float = 0.0) -> torch.Tensor:
    r"""Draw K = ``n_samples`` states x_0 ~ p_psi(x_0 | c) by the guided reverse process
    (:func:`rfstudy.models.sampling.guided_sample`), for t = T_d..1 (Algorithm 1 lines 9-13):

    1. one batched forward of 2K rows on the same x_t (:meth:`Denoiser.forward_planned`):
       eps_psi(x_t, t, c) for rows 0..K-1 and the unconditional eps_psi(x_t, t) (null
       conditioner) for rows K..2K-1; K rows only when w = 0;
    2. guided score, eq:ddpm_score: eps~ = (1 + w) eps_psi(x_t, t, c) - w eps_psi(x_t, t);
    3. reverse step, eq:reverese_DDPM:
       x_{t-1} = (x_t - tau_t / sqrt(1 - alpha_bar_t) eps~) / sqrt(alpha_t) + sigma_t z,
       z ~ N(0, I) for t > 1 and z = 0 at t = 1 (Ho et al., Algorithm 2).

    Noise is drawn from ``generator`` in a fixed order (x_T, then every z).

    Parameters
    ----------
    c : normalised conditioner c_l ``(d_c,)``.
    guidance_weight : w >= 0; 0 is the conditional sampler (no unconditional pass).
    sigma : ``beta`` (sigma_t^2 = tau_t) or ``posterior`` (tilde tau_t).
    sampler : ``ddpm`` (the above, the paper's) or ``ddim`` (beyond the paper: DDIM on the same
        denoiser with ``sample_steps`` and ``eta``; ``sigma`` is not used).

    Returns ``(K, 3Q)`` float32 on the model's device.
    """
    scheduler = make_scheduler(schedule, sampler, sigma=sigma, sample_steps=sample_steps, eta=eta)
    k = int(n_samples)
    guided = needs_unconditional(guidance_weight)
    conds = torch.stack([c, model.null_cond]) if guided else c[None]
    with torch.inference_mode():
        plan = model.sampling_plan(schedule.n_steps, conds)

    def denoise(x, t, unconditional):
        eps = model.forward_planned(x, t, plan)
        return (eps[:k], eps[k:]) if unconditional else (eps, None)

    return guided_sample(denoise, scheduler, (k, model.state_dim), guidance_weight=guidance_weight,
                         generator=generator, device=c.device)


def sampler_flops(model: Denoiser, *, n_steps: int, n_samples: int, guided: bool = True,
                  plan_steps: int | None = None) -> int:
    """Multiply-add FLOPs (2 per MAC) of the Linear layers that :func:`sample` runs for one call
    (``n_steps`` denoiser passes; ``plan_steps``: steps of the precomputed tables, default
    ``n_steps``; DDIM runs S passes over a plan of T_d steps)."""
    g = 2 if guided else 1
    k = n_samples
    macs = k * model.down[0].in_features * model.down[0].out_features            # first layer, once
    layers = list(model.down)[1:] + [model.mid] + list(model.up)
    macs += g * k * sum(m.in_features * m.out_features for m in layers)
    macs += g * k * model.out.in_features * model.out.out_features
    macs *= n_steps
    n_steps = n_steps if plan_steps is None else plan_steps
    # once per call: time MLP over T_d steps, conditioner MLP, per-level projections
    emb = model.time_mlp[0].out_features
    tm = sum(m.in_features * m.out_features for m in model.time_mlp if isinstance(m, nn.Linear))
    cm = sum(m.in_features * m.out_features for m in model.cond_mlp if isinstance(m, nn.Linear))
    inj = sum(emb * m.out_features for m in model.inject)
    macs += n_steps * (tm + inj) + g * (cm + inj)
    return 2 * macs

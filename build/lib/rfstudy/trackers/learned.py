r"""The learned trackers of Algorithm 1: the C-DDPM (``ddpm``) and the CNN regressor (``cnn``).

Both share :class:`LearnedTracker`, which holds everything except the model:

- the echo conditioner: RMS normalisation (eq:vae_rms_norm) of the echo input chosen by
  ``features.echo_input`` (raw R_l as in the paper, or R_l X_l^H / N, or R_l R_l^H / N), the VAE posterior mean z_l
  (eq:vae_encode) with the online ELBO update over a replay buffer of recent echoes (Algorithm 1
  line 7; ``vae.update_in_inference`` says whether it continues in inference blocks), the energy
  E_l (eq:echo_energy), c_raw = [z_l, E_l] and the EMA normaliser Norm_c (eq:cond_norm_sinonly),
  updated in every block;
- the state normaliser Norm_x, updated from the true next state in training blocks;
- the replay buffer B of (c_raw_l, x_{l+1}) pairs (Algorithm 1 line 21) and the per-block training
  of ``epochs_per_block`` epochs over its filled part, normalising with the current EMA statistics
  (lines 22-27).

Study decisions: in each block the latent is encoded *before* the block's ELBO update (the order
of Algorithm 1 line 7); predicted distances are clipped to [r_min, R_cell] after the exact
inverse of eq:state_pack_sincos; the CNN (and the DDPM) stop training after the last training
block, as Algorithm 1 line 22 asks.
"""
from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from rfstudy.estimators.features import (EMANormaliser, echo_energy_db, pack_state, raw_conditioner,
                              rms_normalise_two_channel, state_bounds, unpack_state, vae_input)
from rfstudy.models import ReplayBuffer, adam, generator, init_parameters_, resolve_device, train_epochs
from rfstudy.models.cnn import build_cnn, cnn_loss
from rfstudy.models.ddpm import Schedule, build_denoiser, ddpm_loss, sample
from rfstudy.models.vae import OnlineVAE
from rfstudy.trackers.base import Observation, Prediction, TargetState, Tracker



# The learned parts every learned tracker (ddpm, cnn, ddpm_plus, cnn_plus) checkpoints the same way.
_LEARNED_PARTS = ("model", "optimiser", "buffer", "norm_c", "norm_x")
_GENERATORS = ("train_generator", "sample_generator")


def learned_state(tracker) -> dict[str, Any]:
    """state_dict of the model, optimiser, replay buffer, normalisers and torch generators."""
    state = {k: getattr(tracker, k).state_dict() for k in _LEARNED_PARTS}
    state.update({k: getattr(tracker, k).get_state() for k in _GENERATORS})
    return state


def load_learned_state(tracker, state: dict[str, Any]) -> None:
    """Inverse of :func:`learned_state`."""
    for k in _LEARNED_PARTS:
        getattr(tracker, k).load_state_dict(state[k])
    for k in _GENERATORS:
        getattr(tracker, k).set_state(state[k])


class LearnedTracker(Tracker):
    """Shared base of :class:`DDPMTracker` and :class:`CNNTracker` (see the module docstring).

    Subclasses set ``section`` (the parameter section of the model: ``ddpm`` or ``cnn``; its
    ``device`` key places the model and the VAE) and implement :meth:`_build_model`,
    :meth:`_loss` and :meth:`predict`.
    """

    keeps_identity = True
    section: ClassVar[str]

    def __init__(self, params, n_targets: int, *, seed: int):
        super().__init__(params, n_targets, seed=seed)
        self.device = resolve_device(params[self.section].device)
        s_vae, s_model, s_train, s_sample = (int(s) for s in np.random.SeedSequence(self.seed).generate_state(4))
        self.vae = OnlineVAE(params, seed=s_vae, device=self.device)
        self.cond_dim = int(params.vae.latent_dim) + 1          # c_raw = [z, E]
        self.state_dim = 3 * self.n_targets
        f, m = params.features, params[self.section]
        self.norm_c = EMANormaliser(self.cond_dim, rate=f.ema_rate, eps=f.ema_eps)
        self.norm_x = EMANormaliser(self.state_dim, rate=f.ema_rate, eps=f.ema_eps)
        self.buffer = ReplayBuffer(m.buffer_size, [self.cond_dim, self.state_dim], device=self.device)
        self.model = init_parameters_(self._build_model(), generator(s_model)).to(self.device)
        self.optimiser = adam(self.model.parameters(), lr=m.lr, kind=params.optim.adam)
        self.train_generator = generator(s_train, self.device)
        self.sample_generator = generator(s_sample, self.device)
        self.epochs, self.batch_size = int(m.epochs_per_block), int(m.batch_size)
        self.bounds = state_bounds(params)
        self._c_raw: np.ndarray | None = None
        self._training = True
        self._diag: dict[str, float] = {}

    # hooks ----------------------------------------------------------------------------------------
    def _build_model(self) -> torch.nn.Module:
        raise NotImplementedError

    def _loss(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    # the conditioner --------------------------------------------------------------------------
    def observe(self, obs: Observation) -> None:
        """Algorithm 1 lines 6-8: R~_l and E_l, z_l = mu_phi(R~_l), the ELBO update, c_raw and Norm_c.

        ``features.echo_input`` (study decision beyond the paper) picks what is RMS-normalised and
        encoded: the raw echo R_l (the paper), R_l X_l^H / N or R_l R_l^H / N; E_l is always that
        of the raw echo."""
        echo_in = vae_input(obs.echo, obs.transmit, self.params.features.echo_input)
        echo_tilde = rms_normalise_two_channel(echo_in)          # eq:vae_rms_norm
        energy = echo_energy_db(obs.echo)                        # eq:echo_energy
        z = self.vae.encode(echo_tilde)                          # eq:vae_encode
        self._diag = {"echo_energy_db": float(energy)}
        if obs.training or self.params.vae.update_in_inference:
            terms = self.vae.update(echo_tilde)                  # eq:elbo, vae.epochs_per_block epochs
            self._diag.update({f"vae_{k}": v for k, v in terms.items()})
        self._c_raw = raw_conditioner(z, energy)
        self.norm_c.update(self._c_raw)                          # EMA statistics of eq:cond_norm_sinonly
        self._training = bool(obs.training)

    @property
    def raw_conditioner(self) -> np.ndarray:
        """c_raw_l of the last observed block, ``(d_z + 1,)``."""
        if self._c_raw is None:
            raise RuntimeError("observe() a block before predict() / learn()")
        return self._c_raw

    def conditioner(self) -> torch.Tensor:
        """c_l = Norm_c(c_raw_l) (eq:cond_norm_sinonly), float32 on the tracker's device."""
        return torch.as_tensor(self.norm_c(self.raw_conditioner), dtype=torch.float32, device=self.device)

    def _ema_torch(self, norm: EMANormaliser) -> tuple[torch.Tensor, torch.Tensor]:
        as_t = lambda a: torch.as_tensor(a, dtype=torch.float32, device=self.device)  # noqa: E731
        return as_t(norm.mean), as_t(norm.std + norm.eps)

    def _to_prediction(self, x_norm: torch.Tensor) -> Prediction:
        """Norm_x^{-1}, then the inverse of eq:state_pack_sincos; distances clipped to the cell."""
        x = self.norm_x.inverse(x_norm.detach().cpu().numpy().astype(np.float64))
        angles, distances = unpack_state(x, **self.bounds)
        return Prediction(angles, np.clip(distances, self.bounds["d_min"], self.bounds["d_max"]))

    # training ---------------------------------------------------------------------------------
    def learn(self, next_truth: TargetState) -> None:
        """Algorithm 1 lines 20-27: x_{l+1}, Norm_x, push (c_raw_l, x_{l+1}) to B, train over B."""
        if not self._training:                                   # frozen after the training blocks
            return
        x = pack_state(next_truth.angles, next_truth.distances, **self.bounds)   # eq:state_pack_sincos
        self.norm_x.update(x)
        self.buffer.push(self.raw_conditioner, x)
        c_raw, x_raw = self.buffer.tensors()
        mu_c, sd_c = self._ema_torch(self.norm_c)
        mu_x, sd_x = self._ema_torch(self.norm_x)
        c, xn = (c_raw - mu_c) / sd_c, (x_raw - mu_x) / sd_x    # current EMA statistics
        self.model.train()
        losses = train_epochs(self._loss, self.optimiser, [xn, c], epochs=self.epochs,
                              batch_size=self.batch_size, generator=self.train_generator)
        if losses:
            self._diag["train_loss"] = losses[-1]

    def diagnostics(self) -> dict[str, float]:
        return dict(self._diag)

    # checkpoints ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "vae": self.vae.state_dict(),
            **learned_state(self),
            "c_raw": None if self._c_raw is None else torch.from_numpy(self._c_raw.copy()),
            "training": self._training,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.vae.load_state_dict(state["vae"])
        load_learned_state(self, state)
        self._c_raw = None if state["c_raw"] is None else state["c_raw"].numpy().copy()
        self._training = bool(state["training"])


class DDPMTracker(LearnedTracker):
    """The proposed C-DDPM tracker: K = ``ddpm.n_samples`` guided samples of the next state."""

    name = "ddpm"
    section = "ddpm"
    sections = frozenset({"vae", "ddpm", "optim"})

    def __init__(self, params, n_targets: int, *, seed: int):
        super().__init__(params, n_targets, seed=seed)
        self.schedule = Schedule.from_params(params, device=self.device)

    def _build_model(self):
        return build_denoiser(self.params, self.n_targets, self.cond_dim)

    def _loss(self, x, c):
        return ddpm_loss(self.model, self.schedule, x, c, p_drop=self.params.ddpm.p_drop,
                         generator=self.train_generator)         # eq:ddpm_loss_cf

    def sample(self, c: torch.Tensor, *, n_samples: int | None = None, guidance_weight: float | None = None,
               sampler: str | None = None, sample_steps: int | None = None) -> Prediction:
        """K guided samples (eq:ddpm_score, eq:reverese_DDPM) for the normalised conditioner ``c``,
        de-normalised and unpacked. Defaults: K = ddpm.n_samples, w = ddpm.guidance_weight, and
        ddpm.sampler / ddpm.sample_steps (the paper's sampler over all T_d steps unless set to ddim)."""
        d = self.params.ddpm
        self.model.eval()
        x = sample(self.model, self.schedule, c, n_samples=d.n_samples if n_samples is None else n_samples,
                   guidance_weight=d.guidance_weight if guidance_weight is None else guidance_weight,
                   generator=self.sample_generator, sigma=d.sigma,
                   sampler=d.sampler if sampler is None else sampler,
                   sample_steps=d.sample_steps if sample_steps is None else sample_steps, eta=d.ddim_eta)
        return self._to_prediction(x)

    def predict(self, *, n_samples: int | None = None, guidance_weight: float | None = None) -> Prediction:
        """Algorithm 1 lines 9-15 for the last observed block."""
        return self.sample(self.conditioner(), n_samples=n_samples, guidance_weight=guidance_weight)


class CNNTracker(LearnedTracker):
    """Benchmark (iii): the CNN regressor on the same conditioner, K = 1, frozen after training."""

    name = "cnn"
    section = "cnn"
    sections = frozenset({"vae", "cnn", "optim"})

    def _build_model(self):
        return build_cnn(self.params, self.n_targets)

    def _loss(self, x, c):
        return cnn_loss(self.model, x, c)

    def predict(self) -> Prediction:
        self.model.eval()
        with torch.inference_mode():
            x = self.model(self.conditioner()[None])
        return self._to_prediction(x)

r"""The VAE echo encoder of Section II-B / III-B (eq:elbo, eq:vae_encode) and its online update
(Algorithm 1 line 7).

Architecture (study decision; the paper gives only the sizes d_z = 128 and hidden 256): an MLP
encoder ``2 N_r N -> hidden -> hidden -> (mu, log sigma^2) in R^{2 d_z}`` and a mirrored MLP
decoder, SiLU activations, over the flattened RMS-normalised echo R~ (eq:vae_rms_norm). With
``features.echo_input`` beamspace or covariance (study decision beyond the paper) the input is the
RMS-normalised |F_r^H R| / sqrt(N) (N_r N) or R R^H / N (2 N_r N_r) instead (rfstudy.estimators.features.vae_input). The decoder
is Gaussian with unit variance, p_theta(r | z) = N(r; D_theta(z), I), since R~ has unit mean
square per entry (study decision).
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from rfstudy.estimators.features import vae_input_shape
from rfstudy.models import ReplayBuffer, adam, generator, init_parameters_, train_epochs


class VAE(nn.Module):
    r"""Gaussian encoder :math:`q_\phi(\mathbf z|\widetilde{\mathbf R}) = \mathcal N(\mu_\phi,
    \mathrm{diag}\,\sigma_\phi^2)` and decoder :math:`p_\theta(\mathbf r|\mathbf z) =
    \mathcal N(D_\theta(\mathbf z), \mathbf I)` on flattened echoes of ``input_dim = 2 N_r N``."""

    def __init__(self, input_dim: int, *, latent_dim: int, hidden: int):
        super().__init__()
        self.input_dim, self.latent_dim = int(input_dim), int(latent_dim)
        self.encoder = nn.Sequential(nn.Linear(input_dim, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(),
                                     nn.Linear(hidden, 2 * latent_dim))
        self.decoder = nn.Sequential(nn.Linear(latent_dim, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(),
                                     nn.Linear(hidden, input_dim))

    def encode(self, r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu_phi(r), log sigma_phi^2(r)), each ``(B, d_z)``."""
        mu, logvar = self.encoder(r).chunk(2, dim=-1)
        return mu, logvar.clamp(-12.0, 8.0)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(z)

    def elbo_terms(self, r: torch.Tensor, *, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        r"""Per-echo terms of eq:elbo, each ``(B,)``: the reconstruction log-likelihood
        E_q[log p(r|z)] (one reparameterised draw) and D_KL(q(z|r) || N(0, I))."""
        mu, logvar = self.encode(r)
        eps = torch.randn(mu.shape, generator=generator, device=mu.device)    # eps ~ N(0, I)
        z = mu + torch.exp(0.5 * logvar) * eps                                 # z ~ q_phi(z | r)
        recon = self.decode(z)
        log_lik = -0.5 * ((r - recon) ** 2).sum(-1) - 0.5 * r.shape[-1] * math.log(2 * math.pi)
        kl = 0.5 * (mu ** 2 + logvar.exp() - 1.0 - logvar).sum(-1)
        return log_lik, kl


def build_vae(params, n_rx: int | None = None, n_slots: int | None = None, n_tx: int | None = None) -> VAE:
    """The VAE for the echo input ``features.echo_input``: input size 2 N_r N (raw), N_r N
    (beamspace) or 2 N_r N_r (covariance); see rfstudy.estimators.features.vae_input."""
    s, v = params.system, params.vae
    n_rx = s.n_rx if n_rx is None else n_rx
    n_slots = s.n_slots if n_slots is None else n_slots
    n_tx = s.n_tx if n_tx is None else n_tx
    shape = vae_input_shape(params.features.echo_input, n_rx=n_rx, n_tx=n_tx, n_slots=n_slots)
    return VAE(int(np.prod(shape)), latent_dim=v.latent_dim, hidden=v.hidden)


class OnlineVAE:
    """The VAE with its optimiser, replay buffer of recent RMS-normalised echoes and generator.

    :meth:`update` pushes a block's echo and runs ``epochs_per_block`` epochs of ELBO steps over the
    buffer (Algorithm 1 line 7); :meth:`encode` returns the posterior mean z_l (eq:vae_encode),
    deterministic (no sampling, eval mode).
    """

    def __init__(self, params, *, seed: int, device: torch.device | str = "cpu",
                 n_rx: int | None = None, n_slots: int | None = None, n_tx: int | None = None):
        v = params.vae
        self.device = torch.device(device)
        self.model = init_parameters_(build_vae(params, n_rx, n_slots, n_tx), generator(seed)).to(self.device)
        self.optimiser = adam(self.model.parameters(), lr=v.lr, kind=params.optim.adam)
        self.buffer = ReplayBuffer(v.buffer_size, [self.model.input_dim], device=self.device)
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed) + 1)
        self.epochs, self.batch_size = int(v.epochs_per_block), int(v.batch_size)
        self.echo_input = str(params.features.echo_input)
        self.history: list[dict] = []

    def _flat(self, echo_tilde) -> torch.Tensor:
        r = torch.as_tensor(np.asarray(echo_tilde), dtype=torch.float32, device=self.device)
        return r.reshape(-1, self.model.input_dim)

    def encode(self, echo_tilde) -> np.ndarray:
        """Posterior mean mu_phi(R~) (eq:vae_encode): ``(2, N_r, N)`` -> ``(d_z,)``; ``(B, 2, N_r, N)`` -> ``(B, d_z)``."""
        self.model.eval()
        with torch.inference_mode():
            mu, _ = self.model.encode(self._flat(echo_tilde))
        mu = mu.cpu().numpy().astype(np.float64)
        return mu[0] if np.asarray(echo_tilde).ndim == 3 else mu

    def reconstruct(self, echo_tilde) -> np.ndarray:
        """D_theta(mu_phi(R~)) reshaped like the input."""
        self.model.eval()
        shape = np.asarray(echo_tilde).shape
        with torch.inference_mode():
            mu, _ = self.model.encode(self._flat(echo_tilde))
            return self.model.decode(mu).cpu().numpy().reshape(shape)

    def elbo(self, echo_tilde) -> dict[str, float]:
        """Mean per-echo ELBO and its two terms on ``echo_tilde`` (one posterior draw each)."""
        self.model.eval()
        with torch.inference_mode():
            ll, kl = self.model.elbo_terms(self._flat(echo_tilde), generator=self.generator)
        return {"elbo": float((ll - kl).mean()), "log_likelihood": float(ll.mean()), "kl": float(kl.mean())}

    def update(self, echo_tilde) -> dict[str, float]:
        """Push one block's R~ ``(2, N_r, N)`` and run the configured ELBO epochs over the buffer.

        Returns the last epoch's mean per-echo ELBO, log-likelihood and KL (``nan`` with 0 epochs).
        """
        self.buffer.push(self._flat(echo_tilde)[0])
        self.model.train()
        terms: dict[str, torch.Tensor] = {}

        def loss(r):
            ll, kl = self.model.elbo_terms(r, generator=self.generator)
            # float64 sums kept on the device (bit-identical to summing Python floats), read once
            for key, v in (("ll", ll), ("kl", kl)):
                s = v.detach().sum().double()
                terms[key] = terms[key] + s if key in terms else s
            return (kl - ll).mean()                                  # -ELBO of eq:elbo

        hist = [float("nan")]
        for _ in range(self.epochs):
            terms.clear()
            hist = train_epochs(loss, self.optimiser, self.buffer.tensors(), epochs=1,
                                batch_size=self.batch_size, generator=self.generator)
        n = len(self.buffer)
        out = {"elbo": -hist[-1], "log_likelihood": float(terms["ll"]) / n if "ll" in terms else math.nan,
               "kl": float(terms["kl"]) / n if "kl" in terms else math.nan}
        self.history.append(out)
        return out

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "optimiser": self.optimiser.state_dict(),
                "buffer": self.buffer.state_dict(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.buffer.load_state_dict(state["buffer"])
        self.generator.set_state(state["generator"])


def fit_online(vae: OnlineVAE, echo_tilde, *, held_out=None, every: int = 1):
    """Run :meth:`OnlineVAE.update` over the blocks of ``echo_tilde`` ``(L, 2, N_r, N)`` in order.

    Returns a tidy DataFrame with one row per block and set (``buffer``: the last epoch's mean over
    the replay buffer; ``held-out``: the ELBO on ``held_out`` echoes, every ``every`` blocks) and
    the columns block, set, elbo, log_likelihood, kl.
    """
    import pandas as pd

    rows = []
    for l, r in enumerate(np.asarray(echo_tilde)):
        rows.append({"block": l, "set": "buffer", **vae.update(r)})
        if held_out is not None and (l % every == 0 or l == len(echo_tilde) - 1):
            rows.append({"block": l, "set": "held-out", **vae.elbo(held_out)})
    return pd.DataFrame(rows)


def latents_by_beams(vae: OnlineVAE, sims: dict) -> "pd.DataFrame":
    """Posterior-mean latents of the echoes of several simulations (``{beam-set name: sim}``),
    projected jointly on their two principal axes: columns beams, block, pc1, pc2, angle0_deg."""
    import pandas as pd

    from rfstudy.estimators.features import rms_normalise_two_channel, vae_input

    kind = vae.echo_input
    zs = {name: vae.encode(rms_normalise_two_channel(vae_input(sim["echoes"], sim.get("transmit"), kind)))
          for name, sim in sims.items()}
    allz = np.concatenate(list(zs.values()))
    zc = allz - allz.mean(0)
    _, _, vt = np.linalg.svd(zc, full_matrices=False)
    pcs, start, frames = zc @ vt[:2].T, 0, []
    for name, z in zs.items():
        p = pcs[start:start + len(z)]
        start += len(z)
        frames.append(pd.DataFrame({"beams": name, "block": np.arange(len(z)), "pc1": p[:, 0], "pc2": p[:, 1],
                                    "angle0_deg": np.degrees(np.asarray(sims[name]["angles"])[:, 0])}))
    return pd.concat(frames, ignore_index=True)

"""Features of Section III-A/B: the echo's real two-channel form and RMS normalisation
(eq:vae_rms_norm) with the study's choice of what the VAE encodes (``features.echo_input``), the
echo energy (eq:echo_energy), the raw conditioner [z, E], the state vector (eq:state_pack_sincos)
with its exact inverse, and the EMA normalisers Norm_c and Norm_x (eq:cond_norm_sinonly).

Everything is vectorised over leading (batch) axes.
"""
from __future__ import annotations

import numpy as np


# Echo features -----------------------------------------------------------------------------------
def real_two_channel(echo) -> np.ndarray:
    r"""The real two-channel echo :math:`\bar{\mathbf R} = [\Re\{\mathbf R\}; \Im\{\mathbf R\}]`.

    ``echo`` complex ``(..., N_r, N)`` -> real ``(..., 2, N_r, N)``.
    """
    echo = np.asarray(echo)
    return np.stack([echo.real, echo.imag], axis=-3)


def rms_normalise(echo) -> np.ndarray:
    r"""Per-block RMS normalisation of eq:vae_rms_norm.

    .. math:: \widetilde{\mathbf R}_l = \sqrt{2 N_r N}\,\bar{\mathbf R}_l / \|\bar{\mathbf R}_l\|_F

    ``echo`` complex ``(..., N_r, N)`` -> float32 ``(..., 2, N_r, N)`` whose entries have unit mean
    square in every block. An all-zero echo maps to zeros.
    """
    return rms_normalise_two_channel(real_two_channel(echo))


def rms_normalise_two_channel(bar) -> np.ndarray:
    r"""eq:vae_rms_norm on an already real two-channel array ``(..., 2, A, B)``: scaled to unit
    mean square per entry in every block (float32). An all-zero block maps to zeros."""
    bar = np.asarray(bar).astype(np.float64)
    n = bar.shape[-3] * bar.shape[-2] * bar.shape[-1]                   # 2 N_r N
    fro = np.sqrt(np.sum(bar ** 2, axis=(-3, -2, -1), keepdims=True))   # ||R_bar||_F
    scale = np.sqrt(n) / np.where(fro > 0, fro, 1.0)
    return (bar * scale).astype(np.float32)


ECHO_INPUTS = ("raw", "beamspace", "covariance")


def vae_input_shape(kind: str, *, n_rx: int, n_tx: int, n_slots: int) -> tuple[int, int, int]:
    """Shape ``(C, A, B)`` of :func:`vae_input` for ``features.echo_input = kind``:
    raw ``(2, N_r, N)``, beamspace ``(1, N_r, N)``, covariance ``(2, N_r, N_r)``."""
    if kind == "raw":
        return 2, int(n_rx), int(n_slots)
    if kind == "beamspace":
        return 1, int(n_rx), int(n_slots)
    if kind == "covariance":
        return 2, int(n_rx), int(n_rx)
    raise ValueError(f"unknown echo input {kind!r}; known: {ECHO_INPUTS}")


def vae_input(echo, transmit, kind: str = "raw") -> np.ndarray:
    r"""The real two-channel array the VAE encodes (``features.echo_input``; study decision beyond
    the paper), before the RMS normalisation of eq:vae_rms_norm (:func:`rms_normalise_two_channel`).

    - ``raw``: :math:`\bar{\mathbf R}_l` of the paper, ``(..., 2, N_r, N)``;
    - ``beamspace``: the receive-beamspace magnitude :math:`|\mathbf F_r^H \mathbf R_l|/\sqrt N`
      (:math:`\mathbf F_r` the unitary N_r-point DFT), ``(..., 1, N_r, N)``. A target's Doppler
      only rotates the phase of its slots, so the magnitude in its receive beam does not depend on
      it (exactly so for a target alone in its beam). It replaces an earlier ``matched`` input
      :math:`\mathbf R_l\mathbf X_l^H/N`, a zero-Doppler matched filter: the phase rotation
      :math:`e^{j2\pi f' n T_s}` over the N slots decorrelates it from X_l, which at N = 64 cost
      10-18 dB of target power at 0.2-20 m/s (its limit is the 1/N leakage of the random symbols);
    - ``covariance``: the two-channel form of the sample covariance
      :math:`\mathbf R_l \mathbf R_l^H / N`, ``(..., 2, N_r, N_r)`` (needs no X_l).

    ``echo`` complex ``(..., N_r, N)``; ``transmit`` complex ``(..., N_t, N)`` is not used by any
    of these inputs (kept so that a probing-aware input can be added) and may be None.
    """
    echo = np.asarray(echo)
    if kind == "raw":
        return real_two_channel(echo)
    n = echo.shape[-1]
    if kind == "beamspace":
        n_rx = echo.shape[-2]
        F = np.fft.fft(np.eye(n_rx), axis=0) / np.sqrt(n_rx)          # F^H r = unitary DFT of r
        return np.abs(F @ echo)[..., None, :, :] / np.sqrt(n)
    if kind == "covariance":
        return real_two_channel(echo @ np.conj(np.swapaxes(echo, -1, -2)) / n)
    raise ValueError(f"unknown echo input {kind!r}; known: {ECHO_INPUTS}")


def echo_energy_db(echo) -> np.ndarray:
    r"""Echo energy of eq:echo_energy, in dB (of watts when the echo is in sqrt-watts).

    .. math:: E_l = 10\log_{10}\Big(\tfrac{1}{N_r N}\sum_{i,n} |\mathbf R_l[i,n]|^2\Big)

    ``echo`` complex ``(..., N_r, N)`` -> ``(...)`` float64.
    """
    echo = np.asarray(echo)
    power = np.mean(np.abs(echo) ** 2, axis=(-2, -1))
    return 10.0 * np.log10(np.maximum(power, np.finfo(float).tiny))


def raw_conditioner(latent, energy_db) -> np.ndarray:
    r"""The raw conditioner :math:`\mathbf c^{\rm raw}_l = [\mathbf z_l^T, E_l]^T`: ``(..., d_z + 1)``."""
    latent = np.asarray(latent, dtype=np.float64)
    energy_db = np.asarray(energy_db, dtype=np.float64)
    return np.concatenate([latent, energy_db[..., None]], axis=-1)


# State vector ------------------------------------------------------------------------------------
def distance_to_rho(distances, *, d_min: float, d_max: float) -> np.ndarray:
    r""":math:`\rho(d) = \log_{10}(d/d_{\min}) / \log_{10}(d_{\max}/d_{\min})` (eq:state_pack_sincos)."""
    return np.log(np.asarray(distances, dtype=np.float64) / d_min) / np.log(d_max / d_min)


def rho_to_distance(rho, *, d_min: float, d_max: float) -> np.ndarray:
    r"""The exact inverse of :func:`distance_to_rho`: :math:`d = d_{\min} (d_{\max}/d_{\min})^{\rho}`."""
    return d_min * np.exp(np.asarray(rho, dtype=np.float64) * np.log(d_max / d_min))


def pack_state(angles, distances, *, d_min: float, d_max: float) -> np.ndarray:
    r"""The state vector of eq:state_pack_sincos.

    .. math:: \mathbf x_l = [\sin\boldsymbol\theta_l^T,\ \cos\boldsymbol\theta_l^T,\
              \rho(\mathbf d_l)^T]^T \in \mathbb R^{3Q}

    ``angles`` [rad] and ``distances`` [m] ``(..., Q)`` -> ``(..., 3Q)`` float64.
    """
    angles = np.asarray(angles, dtype=np.float64)
    rho = distance_to_rho(distances, d_min=d_min, d_max=d_max)
    return np.concatenate([np.sin(angles), np.cos(angles), rho], axis=-1)


def unpack_state(x, *, d_min: float, d_max: float) -> tuple[np.ndarray, np.ndarray]:
    r"""The exact inverse of :func:`pack_state`: :math:`\theta = \operatorname{atan2}(\sin, \cos)`,
    :math:`d = \rho^{-1}`. ``x`` ``(..., 3Q)`` -> angles [rad] and distances [m], each ``(..., Q)``.

    A sample that is not on the unit circle (a DDPM draw) is projected onto it by atan2; distances
    are not clipped (a caller that needs them in [d_min, d_max] clips).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1] % 3:
        raise ValueError(f"a state vector has 3Q entries, got {x.shape[-1]}")
    s, c, rho = np.split(x, 3, axis=-1)
    return np.arctan2(s, c), rho_to_distance(rho, d_min=d_min, d_max=d_max)


def state_bounds(params) -> dict[str, float]:
    """``d_min = r_min`` and ``d_max = R_cell`` of eq:state_pack_sincos from the parameters."""
    return {"d_min": float(params.system.r_min_m), "d_max": float(params.system.r_cell_m)}


# EMA normalisers ---------------------------------------------------------------------------------
class EMANormaliser:
    r"""Exponential-moving-average normaliser of eq:cond_norm_sinonly (Norm_c and Norm_x).

    .. math:: \mathsf{Norm}(\mathbf c) = (\mathbf c - \boldsymbol\mu)/(\boldsymbol\sigma + \varepsilon)

    Per-coordinate mean and variance follow the exponentially weighted recursion
    ``delta = x - mu; mu += r_n delta; var = (1 - r_n) (var + r_n delta^2)`` with
    ``r_n = max(rate, 1/n)`` after n updates (study decision: the first 1/rate updates are an
    exact running mean and variance, which removes the start-up bias of a zero-initialised EMA;
    afterwards the EMA forgets with the named ``rate``). Before any update it is the identity.

    Parameters
    ----------
    dim : number of coordinates.
    rate : EMA rate r (``features.ema_rate``).
    eps : epsilon of eq:cond_norm_sinonly (``features.ema_eps``).
    """

    def __init__(self, dim: int, *, rate: float, eps: float):
        if not 0 < rate <= 1:
            raise ValueError(f"EMA rate must be in (0, 1], got {rate}")
        self.dim, self.rate, self.eps = int(dim), float(rate), float(eps)
        self.mean = np.zeros(self.dim)
        self.var = np.ones(self.dim)
        self.count = 0

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var)

    def update(self, x) -> None:
        """Fold in one sample ``(dim,)`` or, in order, the rows of ``(B, dim)``."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, self.dim)
        for row in x:                       # one row per block in the trackers
            self.count += 1
            r = max(self.rate, 1.0 / self.count)
            if self.count == 1:
                self.mean, self.var = row.copy(), np.zeros(self.dim)
                continue
            delta = row - self.mean
            self.mean = self.mean + r * delta
            self.var = (1.0 - r) * (self.var + r * delta ** 2)

    def __call__(self, x) -> np.ndarray:
        """Norm(x) of eq:cond_norm_sinonly (any leading shape)."""
        return (np.asarray(x, dtype=np.float64) - self.mean) / (self.std + self.eps)

    normalise = __call__

    def inverse(self, y) -> np.ndarray:
        r""":math:`\mathsf{Norm}^{-1}(\mathbf y) = \mathbf y (\boldsymbol\sigma + \varepsilon) + \boldsymbol\mu`."""
        return np.asarray(y, dtype=np.float64) * (self.std + self.eps) + self.mean

    def state_dict(self) -> dict:
        import torch

        return {"mean": torch.from_numpy(self.mean.copy()), "var": torch.from_numpy(self.var.copy()),
                "count": int(self.count), "rate": self.rate, "eps": self.eps}

    def load_state_dict(self, state: dict) -> None:
        self.mean = state["mean"].numpy().astype(np.float64).copy()
        self.var = state["var"].numpy().astype(np.float64).copy()
        self.count = int(state["count"])
        self.rate, self.eps = float(state["rate"]), float(state["eps"])

r"""The CNN regressor of the paper's benchmark (iii): the conditioner c_l -> the next state x_{l+1}.

Three 1-D convolutions over the conditioner read as a one-channel sequence (channels
1 -> 64 -> 128 -> 128, ReLU), global average pooling over the sequence, and two fully connected
layers 128 -> 128 -> 3Q. Its input is the same normalised conditioner the DDPM sees
(docs/decisions.md, decision 9), its target the Norm_x-normalised state; trained by the mean squared error.
Kernel size ``cnn.kernel_size`` with 'same' padding (study decision).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class CNNRegressor(nn.Module):
    r""":math:`\hat{\mathbf x}_{l+1} = f_{\rm CNN}(\mathbf c_l)`: ``(B, d_c)`` -> ``(B, 3Q)``."""

    def __init__(self, state_dim: int, *, kernel_size: int = 3):
        super().__init__()
        if kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd and positive, got {kernel_size}")
        pad = kernel_size // 2
        self.convs = nn.Sequential(
            nn.Conv1d(1, 64, kernel_size, padding=pad), nn.ReLU(),
            nn.Conv1d(64, 128, kernel_size, padding=pad), nn.ReLU(),
            nn.Conv1d(128, 128, kernel_size, padding=pad), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, state_dim))

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        h = self.convs(c[:, None, :])          # (B, 128, d_c): the conditioner as a 1-channel sequence
        return self.head(h.mean(dim=-1))       # global average pooling, then FC 128 -> 128 -> 3Q


def build_cnn(params, n_targets: int) -> CNNRegressor:
    return CNNRegressor(3 * n_targets, kernel_size=params.cnn.kernel_size)


#: training losses of the regressor: mse (the paper's; a regression for the conditional mean) | l1
#: (for the conditional median per coordinate: ``cnn_plus.loss``)
LOSSES = ("mse", "l1")


def cnn_loss(model: CNNRegressor, x: torch.Tensor, c: torch.Tensor, kind: str = "mse") -> torch.Tensor:
    """Mean squared error (``kind`` mse) or mean absolute error (l1) between the prediction f(c)
    and the normalised next state x."""
    if kind not in LOSSES:
        raise ValueError(f"unknown loss {kind!r}; known: {LOSSES}")
    return F.mse_loss(model(c), x) if kind == "mse" else F.l1_loss(model(c), x)

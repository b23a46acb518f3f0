"""The CNN regressor of benchmark (iii) (rfstudy.models.cnn)."""
from __future__ import annotations

import pytest
import torch

from rfstudy.models import generator, init_parameters_, train_epochs
from rfstudy.models.cnn import CNNRegressor, cnn_loss


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def test_cnn_shapes_and_layers():
    m = CNNRegressor(27, kernel_size=3)
    assert m(torch.zeros(5, 129)).shape == (5, 27)
    convs = [l for l in m.convs if isinstance(l, torch.nn.Conv1d)]
    assert [(c.in_channels, c.out_channels) for c in convs] == [(1, 64), (64, 128), (128, 128)]
    with pytest.raises(ValueError):
        CNNRegressor(3, kernel_size=2)


def test_cnn_fits_a_simple_regression():
    """Targets that a conv + global-average-pool net can represent (local statistics of the
    sequence): the fit explains at least 90 % of the target variance on held-out inputs."""
    g = generator(0)
    c = torch.randn((1024, 17), generator=g)
    x = torch.stack([c.mean(1), (c ** 2).mean(1), (c[:, 1:] * c[:, :-1]).mean(1)], dim=1)
    x = (x - x.mean(0)) / x.std(0)
    m = init_parameters_(CNNRegressor(3), generator(1))
    opt = torch.optim.Adam(m.parameters(), lr=2e-3)
    train_epochs(lambda xb, cb: cnn_loss(m, xb, cb), opt, [x[:768], c[:768]], epochs=30, batch_size=128, generator=g)
    with torch.no_grad():
        mse = float(cnn_loss(m, x[768:], c[768:]))
    assert mse < 0.1

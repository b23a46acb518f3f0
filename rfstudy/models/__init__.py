"""The learned models of Section III: the VAE echo encoder (:mod:`.vae`), the conditional DDPM
with classifier-free guidance (:mod:`.ddpm`) and the CNN regressor of benchmark (iii) (:mod:`.cnn`).

This module holds what they share: the device choice and the minibatch training loop over a
replay buffer.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(name: str = "auto") -> torch.device:
    """``auto`` -> CUDA when present, else CPU; ``cpu``; ``cuda`` (raises if absent)."""
    if name not in DEVICES:
        raise ValueError(f"unknown device {name!r}; known: {DEVICES}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("ddpm.device = cuda but no CUDA device is available")
    return torch.device(name)


def generator(seed: int, device: torch.device | str = "cpu") -> torch.Generator:
    """A torch generator on ``device`` seeded with ``seed`` (no global seeding)."""
    g = torch.Generator(device=device)
    g.manual_seed(int(seed))
    return g


def init_parameters_(module: torch.nn.Module, generator: torch.Generator) -> torch.nn.Module:
    """Re-draw every Linear / Conv1d weight and bias from ``generator`` with torch's default law,
    U(-1/sqrt(fan_in), 1/sqrt(fan_in)), so a model's initial weights depend on its seed only.
    Other parameters (e.g. the DDPM's null conditioner) are left as constructed. Returns ``module``."""
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, (torch.nn.Linear, torch.nn.Conv1d)):
                fan_in = m.weight[0].numel()
                bound = 1.0 / fan_in ** 0.5
                m.weight.uniform_(-bound, bound, generator=generator)
                if m.bias is not None:
                    m.bias.uniform_(-bound, bound, generator=generator)
    return module


ADAM_KINDS = ("foreach", "loop", "fused")


def adam(parameters, *, lr: float, kind: str = "fused") -> torch.optim.Adam:
    """Adam (torch defaults: betas 0.9, 0.999, eps 1e-8, no weight decay) in the implementation
    ``optim.adam``: ``fused`` (one kernel per step, the default), ``foreach`` (multi-tensor;
    bit-identical to ``loop``, measured) or ``loop`` (per-tensor, torch's CPU default); ``fused``
    differs from the other two at float rounding."""
    if kind not in ADAM_KINDS:
        raise ValueError(f"unknown Adam implementation {kind!r}; known: {ADAM_KINDS}")
    if kind == "fused":
        return torch.optim.Adam(parameters, lr=lr, fused=True)
    return torch.optim.Adam(parameters, lr=lr, foreach=(kind == "foreach"))


def train_epochs(loss_fn: Callable[..., torch.Tensor], optimiser: torch.optim.Optimizer,
                 tensors: Sequence[torch.Tensor], *, epochs: int, batch_size: int,
                 generator: torch.Generator) -> list[float]:
    """``epochs`` passes over the rows of ``tensors`` in shuffled minibatches of ``batch_size``.

    ``loss_fn(*batch)`` returns the scalar loss of one minibatch; one optimiser step per
    minibatch. The work is proportional to the number of rows given (the filled part of a
    replay buffer). Returns the mean loss of each epoch.
    """
    n = int(tensors[0].shape[0])
    history: list[float] = []
    if n == 0:
        return history
    device = tensors[0].device
    for _ in range(int(epochs)):
        order = torch.randperm(n, generator=generator, device=generator.device).to(device)
        # the epoch's loss sum stays on the device (float64: the same arithmetic as Python floats,
        # so bit-identical to summing float(loss)), read back once per epoch: no host sync per step
        total = torch.zeros((), dtype=torch.float64, device=device)
        for start in range(0, n, batch_size):
            idx = order[start:start + batch_size]
            loss = loss_fn(*(x[idx] for x in tensors))
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            total += loss.detach().double() * idx.numel()
        history.append(float(total) / n)
    return history


class ReplayBuffer:
    """A ring buffer of the most recent ``capacity`` rows of several aligned tensors.

    ``push(*rows)`` appends one row per field (the oldest is overwritten when full);
    ``tensors()`` returns the filled part of each field.
    """

    def __init__(self, capacity: int, dims: Sequence[int], *, device: torch.device | str = "cpu",
                 dtype: torch.dtype = torch.float32):
        self.capacity = int(capacity)
        self.data = [torch.zeros((self.capacity, int(d)), dtype=dtype, device=device) for d in dims]
        self.count = 0        # rows ever pushed
        self.position = 0     # next row to write

    def __len__(self) -> int:
        return min(self.count, self.capacity)

    def push(self, *rows) -> None:
        for field, row in zip(self.data, rows, strict=True):
            field[self.position] = torch.as_tensor(row, dtype=field.dtype, device=field.device).reshape(-1)
        self.position = (self.position + 1) % self.capacity
        self.count += 1

    def tensors(self) -> list[torch.Tensor]:
        return [field[:len(self)] for field in self.data]

    def state_dict(self) -> dict:
        return {"data": [f.detach().cpu().clone() for f in self.data], "count": self.count,
                "position": self.position, "capacity": self.capacity}

    def load_state_dict(self, state: dict) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"buffer capacity {state['capacity']} != {self.capacity}")
        self.data = [s.to(f.device, f.dtype).clone() for f, s in zip(self.data, state["data"], strict=True)]
        self.count, self.position = int(state["count"]), int(state["position"])

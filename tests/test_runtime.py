"""Process-wide settings (rfstudy.core.runtime): where freed memory goes changes the speed, never a number."""
from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from rfstudy.core import runtime

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"

# a few online VAE updates at the paper's echo size (4096 inputs, 1M-weight layers: the tensors
# whose pages glibc would otherwise map and unmap at every step), their ELBOs printed exactly
VAE_STEPS = """
import sys
import rfstudy.core.runtime as rt
rt.pin_arithmetic()
if sys.argv[1] == "system":
    rt.retain_freed_memory = lambda: False
rt.limit_threads()
import numpy as np, torch
torch.set_num_threads(1)
from rfstudy.core.params import load
from rfstudy.models.vae import OnlineVAE
P = load("ci", **{"system.n_rx": 32, "system.n_slots": 64, "vae.hidden": 256, "vae.latent_dim": 128,
                  "vae.epochs_per_block": 2})
vae = OnlineVAE(P, seed=3)
rng = np.random.default_rng(0)
print([repr(vae.update(rng.standard_normal((2, 32, 64)).astype(np.float32))["elbo"]) for _ in range(6)])
"""


@pytest.mark.skipif(not GLIBC, reason="mallopt is glibc's")
def test_freed_memory_stays_in_the_heap_and_the_numbers_do_not_move():
    assert runtime.retain_freed_memory() is True
    out = {how: subprocess.run([sys.executable, "-c", VAE_STEPS, how], capture_output=True, text=True, check=True,
                               timeout=300).stdout.strip().splitlines()[-1]
           for how in ("system", "heap")}
    assert out["system"] == out["heap"] and "nan" not in out["heap"]


def test_without_glibc_nothing_changes(monkeypatch):
    monkeypatch.setattr(platform, "libc_ver", lambda: ("", ""))
    assert runtime.retain_freed_memory() is False

"""What a profile will cost before it runs: a memory estimate (refused at load time when it does not
fit this machine) and a projected duration (announced by the CLI when it exceeds a day).

Both are simple, documented models of the study's code, not measurements; they are meant to catch
a profile that cannot work (``system.n_tx = 100000``, ``ddpm.n_samples = 10**8``) or would take
weeks (``system.n_blocks = 10**6``), before the first notebook starts.

Memory (bytes) of the heaviest single closed-loop run of the profile, plus what one notebook
holds next to it (every run executes in one notebook kernel):

- ``interpreter``: Python, NumPy, PyTorch and pandas loaded, :data:`BASE_BYTES`.
- ``vae.hidden`` / ``ddpm.hidden`` / ``cnn``: model weights in float32 times 4 (weights,
  gradients and Adam's two moments), exact parameter counts of rfstudy.models (the U-Net's widths
  ``hidden / 2^i``, the VAE's ``2 N_r N -> hidden -> hidden -> 2 d_z`` MLP and mirror).
- ``*.buffer_size``: the replay buffers, preallocated at capacity (float32 rows), and the
  normalised copy a training epoch makes of them.
- ``*.batch_size`` / ``ddpm.n_samples``: activations of one training minibatch (kept for the
  backward pass) and of one guided sampling step (conditional and unconditional, 2K rows).
- ``clutter.n_patches`` / ``system.n_slots``: one block's echo synthesis, complex128 arrays of
  (targets + patches) x (N_t + N_r + 3 N) (rfstudy.sim.echo.echo) and the block's echo and transmit.
- ``system.n_blocks``: the result rows the loop carries (measured: about 1850 + 75 Q bytes per
  block in memory, 450 + 75 Q serialised) and the checkpoint being written (the state serialised
  twice: ``torch.save`` into memory, then the envelope's copy).
- ``system.n_train_blocks``: notebooks 02-03 simulate up to six sets of about ``1.25 L_train``
  blocks (echo and transmit, complex128).
- ``system.n_blocks`` again: the combined study table of notebook 05 (every run's rows, held
  twice while they are concatenated).

The refusal names the key of the largest term. The machine's memory is the smaller of
``MemTotal`` (``/proc/meminfo``) and a cgroup limit (``/sys/fs/cgroup/memory.max``);
``RFSTUDY_MEMORY_BYTES`` overrides it (a batch job's allocation, or a test).

Duration (seconds) of notebook 05's runs (``methods x q_values x seeds`` and its second study at
Q = ``scene.n_targets``), each ``L_train`` training blocks and ``L - L_train`` inference blocks:

    t_block = OVERHEAD_S + FLOP_numpy / NUMPY_FLOPS + FLOP_train / TRAIN_FLOPS
              + FLOP_forward / FORWARD_FLOPS + optimiser steps * OPT_STEP_S + T_d * SAMPLER_STEP_S

with FLOP counts of the study's code: the echo synthesis, MUSIC/ESPRIT, the online VAE's
``epochs x filled buffer`` ELBO steps (6 FLOP per weight per row, forward and backward), the
DDPM's ``epochs x filled buffer`` denoising steps in training blocks and its ``T_d x 2K`` guided
sampler passes (2 FLOP per weight per row), the CNN's convolutions, and the Stone Soup trackers'
pure-Python time per target (:data:`STONESOUP_TARGET_S`). The rates are calibrated on
the per-block costs measured by ``python -m rfstudy.bench cost`` at the paper's sizes on a 2-core
CPU (README, "What it costs"): the model gives DDPM 1.15 / 0.89 s per training / inference block
(measured 1.10 / 0.92), CNN 1.47 / 0.39 (0.80 / 0.31), classical methods 2.5 ms (1.8-2.8 ms), and
35 h for the paper profile's notebook 05 (projected from the measurements: 32 h with the second
study), 5 min for quick's (measured: 6 min). A factor of two either way is to be expected.
It leaves out notebooks 01-04 (minutes to a few hours at the paper's sizes).
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping

DAY_S = 86_400.0
BASE_BYTES = 600 * 2**20          # the interpreter with NumPy, PyTorch, pandas and matplotlib loaded
OVERHEAD_S = 2.0e-3               # Python work of one block that does not scale with the sizes
TRAIN_FLOPS = 80e9                # float32 training steps (small minibatches), FLOP/s, 2-core CPU
FORWARD_FLOPS = 226e9             # the guided sampler's batched forward passes (rfstudy.bench sampler)
NUMPY_FLOPS = 5e9                 # complex128 NumPy work of one block (echo, MUSIC/ESPRIT, beam scores)
OPT_STEP_S = 1.0e-3               # fixed cost of one optimiser step of a small model (torch op overheads)
SAMPLER_STEP_S = 0.2e-3           # fixed cost of one reverse step of the guided sampler
# Stone Soup trackers are pure Python per target and block: seconds per target on top of the KF's
# (README: 3.1x / 5.4x the KF's block at Q = 9, measured side by side)
STONESOUP_TARGET_S = {"stonesoup_gnn": 0.7e-3, "stonesoup_jpda": 1.4e-3}
MEMORY_ENV = "RFSTUDY_MEMORY_BYTES"
F32, C128 = 4, 16


def _tree(params: Any) -> Mapping:
    return params.to_dict() if hasattr(params, "to_dict") else params


def methods(d: Mapping) -> list[str]:
    return list(d["run"]["methods"]) + list(d["run"].get("extra_methods", []))


def family(method: str) -> str:
    """The cost family of a method: ``ddpm``, ``cnn`` (learned), ``kf`` or ``subspace``."""
    for name in ("ddpm", "cnn", "kf"):
        if method.startswith(name):
            return name
    if method in ("music", "esprit"):
        return "subspace"
    if method.startswith("stonesoup"):
        return method
    return "ddpm"                   # unknown: the most expensive, to be safe


# Model sizes (exact parameter counts of rfstudy.models) --------------------------------------------
def vae_input_dim(d: Mapping) -> int:
    s, kind = d["system"], d["features"]["echo_input"]
    other = {"raw": s["n_slots"], "matched": s["n_tx"], "covariance": s["n_rx"]}.get(kind, s["n_slots"])
    return 2 * s["n_rx"] * other


def vae_weights(d: Mapping) -> int:
    n, h, z = vae_input_dim(d), d["vae"]["hidden"], d["vae"]["latent_dim"]
    enc = (n * h + h) + (h * h + h) + (h * 2 * z + 2 * z)
    dec = (z * h + h) + (h * h + h) + (h * n + n)
    return enc + dec


def ddpm_weights(d: Mapping, q: int) -> tuple[int, int]:
    """``(all weights, weights of the per-sample path)`` of rfstudy.models.ddpm.Denoiser."""
    m = d["ddpm"]
    h, levels, te = m["hidden"], m["n_levels"], m["time_embed_dim"]
    state, cond = 3 * q, d["vae"]["latent_dim"] + 1
    widths = [max(h // 2 ** i, 1) for i in range(levels)]
    emb = h
    mlps = (te * emb + emb + emb * emb + emb) + (cond * emb + emb + emb * emb + emb) + cond
    ins = [state] + widths[:-1]
    down = sum(i * o + o for i, o in zip(ins, widths))
    mid = widths[-1] ** 2 + widths[-1]
    up_out = [widths[max(i - 1, 0)] for i in range(levels)]
    up_in = [(up_out[i + 1] if i + 1 < levels else widths[-1]) + widths[i] for i in range(levels)]
    up = sum(i * o + o for i, o in zip(up_in, up_out))
    inject = emb * (sum(widths) + widths[-1] + sum(up_out))
    out = widths[0] * state + state
    core = down + mid + up + out
    return mlps + core + inject, core


def cnn_macs(d: Mapping, q: int) -> tuple[int, int]:
    """``(weights, multiply-adds per sample)`` of rfstudy.models.cnn.CNNRegressor."""
    k, length = d["cnn"]["kernel_size"], d["vae"]["latent_dim"] + 1
    conv = k * (1 * 64 + 64 * 128 + 128 * 128) + 64 + 128 + 128
    head = 128 * 128 + 128 + 128 * 3 * q + 3 * q
    return conv + head, length * (conv - 320) + head


# Memory --------------------------------------------------------------------------------------------
def machine_memory() -> int:
    """Bytes of memory this process may use: MemTotal, a cgroup limit, or RFSTUDY_MEMORY_BYTES."""
    from rfstudy.core import envvars

    env = envvars.memory_bytes()      # a bad value: EnvironmentVariableError naming the variable
    if env is not None:
        return env
    limits = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                limits.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        raw = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if raw.isdigit():
            limits.append(int(raw))
    except OSError:
        pass
    if not limits:
        try:
            limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
        except (ValueError, OSError, AttributeError):
            return 1 << 62
    return min(limits)


def run_memory(d: Mapping, method: str, q: int) -> dict[str, tuple[str, float]]:
    """Terms of the memory of one run: ``{what: (key, bytes)}``."""
    s, fam = d["system"], family(method)
    terms: dict[str, tuple[str, float]] = {}
    scatterers = q + d["clutter"]["n_patches"]
    terms["echo synthesis of one block"] = (
        "clutter.n_patches" if d["clutter"]["n_patches"] > q else "system.n_slots",
        C128 * (scatterers * (s["n_tx"] + s["n_rx"] + 3 * s["n_slots"])
                + (s["n_rx"] + s["n_tx"]) * s["n_slots"] + d["clutter"]["n_patches"] * s["n_tx"]))
    terms["codebook and beam scores"] = ("system.codebook_size", C128 * s["codebook_size"] * s["n_tx"]
                                         + 8 * d["ddpm"]["n_samples"] * q * s["codebook_size"])
    terms["MUSIC grid"] = ("doa.music_grid", C128 * 4 * d["doa"]["music_grid"] + C128 * 4 * s["n_rx"] ** 2)
    row_mem, row_ser = 1850 + 75 * q, 450 + 75 * q
    state: dict[str, float] = {"system.n_blocks": row_ser * s["n_blocks"]}   # serialised, by key
    if fam in ("ddpm", "cnn"):
        v = d["vae"]
        nv = vae_weights(d)
        terms["VAE weights and Adam state"] = ("vae.hidden", 4 * F32 * nv)
        terms["VAE replay buffer"] = ("vae.buffer_size", 2 * F32 * v["buffer_size"] * vae_input_dim(d))
        terms["VAE minibatch activations"] = ("vae.batch_size", 3 * F32 * min(v["batch_size"], v["buffer_size"])
                                              * (vae_input_dim(d) * 2 + 4 * v["hidden"] + 4 * v["latent_dim"]))
        state["vae.hidden"] = 3 * F32 * nv
        state["vae.buffer_size"] = F32 * v["buffer_size"] * vae_input_dim(d)
        m = d[fam]
        rows = 2 * F32 * m["buffer_size"] * (d["vae"]["latent_dim"] + 1 + 3 * q)
        terms[f"{fam} replay buffer"] = (f"{fam}.buffer_size", rows)
        batch = min(m["batch_size"], m["buffer_size"])
        if fam == "ddpm":
            n_all, _ = ddpm_weights(d, q)
            h, lv = m["hidden"], m["n_levels"]
            width_sum = sum(max(h // 2 ** i, 1) for i in range(lv))
            terms["U-Net weights and Adam state"] = ("ddpm.hidden", 4 * F32 * n_all)
            terms["U-Net minibatch activations"] = ("ddpm.batch_size", 3 * F32 * batch * (4 * width_sum + 2 * h))
            terms["guided sampler activations"] = ("ddpm.n_samples", 3 * F32 * 2 * m["n_samples"]
                                                   * (4 * width_sum + 2 * h + 3 * q))
            state["ddpm.hidden"] = 3 * F32 * n_all
        else:
            n_all, _ = cnn_macs(d, q)
            length = d["vae"]["latent_dim"] + 1
            terms["CNN weights and Adam state"] = ("cnn.kernel_size", 4 * F32 * n_all)
            terms["CNN minibatch activations"] = ("cnn.batch_size", 2 * F32 * batch * length * (64 + 128 + 128))
            state["cnn.kernel_size"] = 3 * F32 * n_all
        state[f"{fam}.buffer_size"] = rows / 2
    rows_key = "system.n_blocks"
    terms["result rows carried by the loop"] = (rows_key, row_mem * s["n_blocks"])
    terms["checkpoint being written"] = (max(state, key=state.get), 2 * sum(state.values()))
    return terms


def memory(params: Any) -> tuple[float, dict[str, tuple[str, float]]]:
    """``(bytes, terms)`` of the profile's heaviest run with what its notebook holds besides."""
    d = _tree(params)
    s = d["system"]
    qs = list(d["scene"]["q_values"]) + [d["scene"]["n_targets"]]
    best: tuple[float, dict] = (-1.0, {})
    for method in dict.fromkeys(methods(d)) or ["kf"]:
        for q in (max(qs),):
            terms = run_memory(d, method, q)
            total = sum(b for _, b in terms.values())
            if total > best[0]:
                best = (total, terms)
    terms = dict(best[1])
    n_runs = len(methods(d)) * (len(d["scene"]["q_values"]) + 1) * len(d["seeds"])
    # each run's table read back, and their concatenation (measured ~520 bytes per row at Q = 3)
    terms["study table of notebook 05"] = ("system.n_blocks", 2 * n_runs * s["n_blocks"] * (450 + 75 * max(qs)))
    terms["simulated blocks of notebooks 02-03"] = (
        "system.n_train_blocks", 6 * 1.25 * s["n_train_blocks"] * (s["n_rx"] + s["n_tx"]) * s["n_slots"] * C128)
    terms["interpreter and libraries"] = ("", BASE_BYTES)
    return sum(b for _, b in terms.values()), terms


def memory_refusal(params: Any) -> tuple[str, str] | None:
    """``(key, message)`` when the profile's estimated memory exceeds this machine's, else None."""
    total, terms = memory(params)
    have = machine_memory()
    if total <= have:
        return None
    what, (key, big) = max(terms.items(), key=lambda kv: kv[1][1])
    return key or "system.n_blocks", (
        f"the profile needs about {gib(total)} of memory, this machine has {gib(have)} (largest part: "
        f"{what}, {gib(big)}); reduce it (memory model: rfstudy.core.budget; {MEMORY_ENV} overrides the "
        f"machine's size)")


def gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 / 10 else f"{n / 2**20:.3g} MiB"


# Duration ------------------------------------------------------------------------------------------
def block_seconds(params: Any, method: str, q: int) -> tuple[float, float]:
    """Projected seconds of one ``(training, inference)`` block of ``method`` at ``Q = q``."""
    d = _tree(params)
    s, fam = d["system"], family(method)
    scatterers = q + d["clutter"]["n_patches"]
    numpy = 8 * (scatterers * (s["n_tx"] + s["n_rx"] + 2 * s["n_slots"]) + s["n_rx"] * s["n_tx"] * s["n_slots"])
    numpy += 8 * s["n_beams"] * s["n_tx"] * s["n_slots"] + 8 * d["ddpm"]["n_samples"] * q * s["codebook_size"]
    if fam in ("kf", "subspace") or fam.startswith("stonesoup"):
        n_rx = s["n_rx"]
        numpy += 8 * n_rx * n_rx * s["n_slots"] + 30 * n_rx ** 3 \
            + 5 * d["doa"]["music_grid"] * math.log2(d["doa"]["music_grid"])
        t = OVERHEAD_S + numpy / NUMPY_FLOPS + STONESOUP_TARGET_S.get(fam, 2 * STONESOUP_TARGET_S["stonesoup_jpda"]
                                                                      if fam.startswith("stonesoup") else 0.0) * q
        return t, t
    train = forward = 0.0
    v = d["vae"]
    fill_train = min(v["buffer_size"], max(s["n_train_blocks"] / 2, 1))
    fill_all = min(v["buffer_size"], max(s["n_blocks"] / 2, 1))
    vae_step = 6 * vae_weights(d) * v["epochs_per_block"]
    vae_train, vae_inf = vae_step * fill_train, (vae_step * fill_all if v["update_in_inference"] else 0.0)
    m = d[fam]
    fill = min(m["buffer_size"], max(s["n_train_blocks"] / 2, 1))
    vae_steps = v["epochs_per_block"] * math.ceil(fill_all / v["batch_size"])
    steps = m["epochs_per_block"] * math.ceil(fill / m["batch_size"])
    fixed = 0.0
    if fam == "ddpm":
        n_all, core = ddpm_weights(d, q)
        train = 6 * n_all * m["epochs_per_block"] * fill
        forward = 2 * core * m["n_steps"] * 2 * m["n_samples"]
        fixed = m["n_steps"] * SAMPLER_STEP_S
    else:
        _, macs = cnn_macs(d, q)
        train = 6 * macs * m["epochs_per_block"] * fill
        forward = 2 * macs
    base = OVERHEAD_S + numpy / NUMPY_FLOPS + forward / FORWARD_FLOPS + fixed
    t_train = base + (vae_train + train) / TRAIN_FLOPS + (vae_steps + steps) * OPT_STEP_S
    t_inf = base + vae_inf / TRAIN_FLOPS + (vae_steps if v["update_in_inference"] else 0) * OPT_STEP_S
    return t_train, t_inf


def runs(params: Any) -> list[tuple[str, int, int]]:
    """``(method, Q, seed)`` of notebook 05's runs: the study and its second study at ``n_targets``."""
    d = _tree(params)
    out = [(m, int(q), int(s)) for m in methods(d) for q in d["scene"]["q_values"] for s in d["seeds"]]
    out += [(m, int(d["scene"]["n_targets"]), int(s)) for m in methods(d) for s in d["seeds"]]
    return out


def projected_seconds(params: Any) -> float:
    d = _tree(params)
    s = d["system"]
    total = 0.0
    cache: dict[tuple[str, int], tuple[float, float]] = {}
    for method, q, _ in runs(d):
        key = (family(method), q)
        if key not in cache:
            cache[key] = block_seconds(d, method, q)
        t_train, t_inf = cache[key]
        total += s["n_train_blocks"] * t_train + (s["n_blocks"] - s["n_train_blocks"]) * t_inf
    return total


def describe(params: Any) -> str:
    d = _tree(params)
    return (f"{len(runs(d))} closed-loop runs of L = {d['system']['n_blocks']} blocks in notebook 05 "
            f"on a 2-core CPU")


def human(seconds: float) -> str:
    if seconds >= 2 * DAY_S:
        return f"{seconds / DAY_S:.1f} days"
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.0f} min"

"""Cost of the paper profile: measured per-block time of every method, projected to the full study.

``python -m rfstudy.bench cost [--profile paper] [--methods ddpm,kf] [--q 9] [--train 3]
[--late 2] [--infer 3] [--set KEY=VALUE ...]``

For each method it builds one :class:`rfstudy.study.closed_loop.ClosedLoop` with the profile's parameters,
changing only ``system.n_train_blocks`` (to ``--train + --late``) and ``system.n_blocks``
(to ``--train + --late + --infer``) so that it reaches inference after a few blocks; every size that sets the
cost of a block (N_t, N_r, N, K, T_d, U-Net width, epochs per block, batch and buffer sizes) is
the profile's. It times each ``step()`` (wall clock, this process, ``torch`` default threads
unless ``run.torch_threads`` says otherwise) and takes medians (see :func:`measure`: early
training blocks, late training blocks with replay buffers filled as at block L_train, and
inference blocks, also with full buffers), and projects

    time per run = L_train * t_train + (L - L_train) * t_infer
    time per method = time per run * |q_values| * |seeds|

with the profile's L, L_train, Q values and seeds, and t_train the mean of the early and late
training costs (training cost grows about linearly with the buffer fill over the L_train
blocks). All runs are assumed to cost what Q = ``--q`` costs (default scene.n_targets = 9, the
middle of the paper's Q values).

It also writes one checkpoint of each loop with :func:`rfstudy.study.store.save_checkpoint` and prints
its size (and its growth per block, from the result rows and buffers), the disk one run needs.
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch


def _fmt_s(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _fmt_b(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024


def replay_buffers(obj, depth: int = 2) -> list:
    """The :class:`rfstudy.models.ReplayBuffer` objects held by ``obj`` or its attributes."""
    from rfstudy.models import ReplayBuffer

    found, seen = [], set()

    def walk(o, d):
        if id(o) in seen:
            return
        seen.add(id(o))
        if isinstance(o, ReplayBuffer):
            found.append(o)
            return
        if d > 0 and hasattr(o, "__dict__") and not isinstance(o, type):
            for v in vars(o).values():
                walk(v, d - 1)
    walk(obj, depth)
    return found


def fill_buffers(tracker, n_blocks: int) -> list[tuple[int, int]]:
    """Make every replay buffer of ``tracker`` as full as after ``n_blocks`` blocks (``min(n, B)``
    rows). The extra rows are copies of the rows the loop has pushed so far, in turn: real rows,
    with the magnitudes training sees. (Zero rows would normalise to huge values under the EMA
    statistics, |x| up to 1e4, and train on subnormal floats: 2.25x slower DDPM training blocks
    than real rows, measured.) Timing only: the numbers of a loop treated so are not results.
    Returns ``(fill, capacity)`` per buffer."""
    out = []
    for buf in replay_buffers(tracker):
        have = len(buf)
        fill = min(int(n_blocks), buf.capacity)
        if have == 0:
            raise ValueError("fill_buffers needs at least one real row in every buffer; run a block first")
        if fill > have:
            src = torch.arange(have, fill) % have       # cycle the real rows
            for field in buf.data:
                field[have:fill] = field[src]
            buf.count = fill
            buf.position = fill % buf.capacity
        out.append((len(buf), buf.capacity))
    return out


def measure(params, method: str, n_targets: int, *, seed: int = 0, n_train: int = 3,
            n_late: int = 2, n_infer: int = 3) -> dict:
    """Time training and inference blocks of one loop at ``params``' sizes.

    The loop (profile sizes, ``system.n_train_blocks = n_train + n_late``,
    ``system.n_blocks = n_train + n_late + n_infer``) runs ``n_train`` training blocks as they
    come ("early": near-empty replay buffers; the first block is set-up and not used), then its
    replay buffers are filled to what the profile's last training block sees (:func:`fill_buffers`
    with L_train) and it runs ``n_late`` more training blocks ("late") and ``n_infer`` inference
    blocks. The cost of a training block grows about linearly with the buffer fill, so the
    projection uses their mean, ``t_train = (t_early + t_late) / 2``.

    Returns the per-block times (lists, seconds), the medians and the checkpoint size in bytes
    after the first and the last block (and its growth per block: the result rows).
    """
    from rfstudy.study import store
    from rfstudy.study.closed_loop import ClosedLoop

    n_train_total = int(n_train) + int(n_late)
    p = params.with_overrides(**{"system.n_train_blocks": n_train_total,
                                 "system.n_blocks": n_train_total + int(n_infer)})
    t0 = time.perf_counter()
    loop = ClosedLoop(p, method, n_targets, seed)
    build_s = time.perf_counter() - t0
    times, ckpt, fills = [], {}, []
    with tempfile.TemporaryDirectory() as tmp:
        while not loop.done:
            if loop.block == int(n_train):
                fills = fill_buffers(loop.tracker, int(params.system.n_train_blocks))
            t0 = time.perf_counter()
            loop.step()
            times.append(time.perf_counter() - t0)
            if loop.block in (1, loop.n_blocks):
                ckpt[loop.block] = store.save_checkpoint(Path(tmp) / f"ckpt-{loop.block}.pt",
                                                         loop.state_dict(), key="bench", block=loop.block)
    early, late, infer = times[:n_train], times[n_train:n_train_total], times[n_train_total:]
    t_early = statistics.median(early[1:] if len(early) > 1 else early)
    t_late = statistics.median(late) if late else t_early
    t_infer = statistics.median(infer) if infer else float("nan")
    # where the time goes: the runner's own per-phase wall times of the tracker (rows time_*)
    parts = {}
    for phase, idx in (("late", range(n_train, n_train_total)), ("infer", range(n_train_total, len(times)))):
        rows = [loop.rows[i] for i in idx]
        parts[phase] = {k: statistics.median(r.get(f"time_{k}_s", float("nan")) for r in rows) if rows else float("nan")
                        for k in ("observe", "predict", "learn")}
    b1, b2 = min(ckpt), max(ckpt)
    growth = (ckpt[b2] - ckpt[b1]) / (b2 - b1) if b2 > b1 else 0.0
    return {"method": method, "Q": n_targets, "build_s": build_s, "train_s": early + late,
            "early_s": early, "late_s": late, "infer_s": infer, "fills": fills,
            "t_early": t_early, "t_late": t_late, "t_train": 0.5 * (t_early + t_late),
            "t_infer": t_infer, "parts": parts,
            "t_train_min": 0.5 * (min(early[1:] or early) + min(late or early[1:] or early)),
            "t_infer_min": min(infer) if infer else float("nan"), "ckpt_bytes": ckpt[b2], "ckpt_first_bytes": ckpt[b1],
            "ckpt_growth_per_block": growth}


def project(params, m: dict) -> dict:
    """Projected wall time of one run and of every run of the method in the profile."""
    s = params.system
    per_run = s.n_train_blocks * m["t_train"] + (s.n_blocks - s.n_train_blocks) * m["t_infer"]
    n_runs = len(params.scene.q_values) * len(params.seeds)
    # A checkpoint late in the run: rows and buffers grow (buffers at most to their capacity), so
    # the linear growth to block L is an upper bound.
    ckpt_late = m["ckpt_bytes"] + m["ckpt_growth_per_block"] * (s.n_blocks - (m_blocks(m)))
    per_run_min = s.n_train_blocks * m["t_train_min"] + (s.n_blocks - s.n_train_blocks) * m["t_infer_min"]
    return {"per_run_s": per_run, "n_runs": n_runs, "per_method_s": per_run * n_runs,
            "per_method_min_s": per_run_min * n_runs,
            "ckpt_late_bytes": ckpt_late}


def m_blocks(m: dict) -> int:
    return len(m["early_s"]) + len(m["late_s"]) + len(m["infer_s"])


def main(argv=None) -> int:
    from rfstudy.core import runtime
    from rfstudy.core.params import load, parse_overrides

    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench cost", description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="paper", help="profile whose sizes are measured (default paper)")
    ap.add_argument("--methods", default="", help="comma-separated methods (default: run.methods + run.extra_methods)")
    ap.add_argument("--q", type=int, default=0, help="Q of the timed loops (default: scene.n_targets)")
    ap.add_argument("--train", type=int, default=2, help="early training blocks timed (plus one set-up block, not used)")
    ap.add_argument("--late", type=int, default=2, help="training blocks timed with L_train-full buffers")
    ap.add_argument("--infer", type=int, default=2, help="inference blocks timed")
    ap.add_argument("--budget", type=float, default=2.0,
                    help="seconds per phase: methods whose blocks are cheap time up to 40 blocks per phase "
                         "(a 2-block pilot picks the count; 0: no pilot, exactly the counts above)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a parameter")
    args = ap.parse_args(argv)
    params = load(args.profile, **parse_overrides("; ".join(args.set)))
    runtime.apply_torch_threads(params)
    methods = [m for m in args.methods.split(",") if m] or list(params.run.methods) + list(params.run.extra_methods)
    q = args.q or int(params.scene.n_targets)
    s = params.system
    print(f"cost: profile {params.profile}, Q = {q}, timing at least {args.train} early + {args.late} late "
          f"training + {args.infer} inference blocks per method (budget {args.budget} s per phase); torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"cuda {'yes: ' + torch.cuda.get_device_name() if torch.cuda.is_available() else 'no'}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    print(f"projection: L = {s.n_blocks}, L_train = {s.n_train_blocks}, Q values {list(params.scene.q_values)}, "
          f"seeds {list(params.seeds)}")
    header = (f"{'method':14s} {'build':>8s} {'train/blk':>10s} {'infer/blk':>10s} {'per run':>10s} "
              f"{'runs':>5s} {'per method':>11s} {'ckpt':>10s} {'ckpt@L':>10s}")
    print(header)
    total, total_min, disk = 0.0, 0.0, 0.0
    for method in methods:
        counts = (args.train, args.late, args.infer)
        if args.budget > 0:   # cheap methods: time more blocks, up to `budget` seconds per phase
            pilot = measure(params, method, q, n_train=1, n_late=0, n_infer=1)
            per = max(pilot["t_infer"], pilot["t_early"] if len(pilot["early_s"]) else 0.0, 1e-4)
            extra = min(40, int(args.budget / per))
            counts = tuple(max(c, extra) for c in counts)
        m = measure(params, method, q, n_train=counts[0] + 1, n_late=counts[1], n_infer=counts[2])
        pr = project(params, m)
        total += pr["per_method_s"]
        total_min += pr["per_method_min_s"]
        disk = max(disk, pr["ckpt_late_bytes"])
        print(f"{method:14s} {_fmt_s(m['build_s']):>8s} {m['t_train']:10.4f} {m['t_infer']:10.4f} "
              f"{_fmt_s(pr['per_run_s']):>10s} {pr['n_runs']:5d} {_fmt_s(pr['per_method_s']):>11s} "
              f"{_fmt_b(m['ckpt_bytes']):>10s} {_fmt_b(pr['ckpt_late_bytes']):>10s}", flush=True)
        short = lambda ts: [round(t, 4) for t in ts[:6]] + (["..."] if len(ts) > 6 else [])  # noqa: E731
        print(f"{'':14s} blocks [s]: early training {short(m['early_s'])}, late training "
              f"{short(m['late_s'])} (replay buffers fill/capacity {m['fills']}), "
              f"inference {short(m['infer_s'])}; fastest-block projection {_fmt_s(pr['per_method_min_s'])}",
              flush=True)
        print(f"{'':14s} tracker medians [s]: " + "; ".join(
            f"{ph}: " + ", ".join(f"{k} {v:.4f}" for k, v in d.items()) for ph, d in m["parts"].items())
            + " (the rest of a block is the scene, echo and beam selection)", flush=True)
    keep = int(params.run.keep_checkpoints)
    print(f"total projected (one process, runs in sequence): {_fmt_s(total)} from median blocks, "
          f"{_fmt_s(total_min)} from the fastest block of each phase; load average now "
          f"{os.getloadavg()[0]:.2f} (other processes on these CPUs slow every number above)")
    print(f"disk: at most {keep + 1} checkpoints per run in progress ({keep} kept + 1 being written), "
          f"largest projected checkpoint {_fmt_b(disk)} -> {_fmt_b((keep + 1) * disk)} per running run; "
          f"a finished run keeps only result.parquet + meta.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

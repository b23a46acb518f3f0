"""Benchmark helpers: real rows in the cost benchmark's buffers, the scheduling model of the
projection, the analytic FLOP counts of the floor benchmark."""
from __future__ import annotations

from torch import nn

from rfstudy.bench.cost import fill_buffers, replay_buffers
from rfstudy.bench.floor import training_macs_per_row
from rfstudy.bench.study import lpt_makespan, paper_batches
from rfstudy.study.runner import ClosedLoop


def test_fill_buffers_copies_real_rows(ci_params):
    loop = ClosedLoop(ci_params, "ddpm", 3, 0)
    loop.run(3)
    before = [b.tensors()[0].clone() for b in replay_buffers(loop.tracker)]
    fills = fill_buffers(loop.tracker, 10)
    assert [f for f, _ in fills] == [min(10, b.capacity) for b in replay_buffers(loop.tracker)]
    for buf, old in zip(replay_buffers(loop.tracker), before):
        rows = buf.tensors()[0]
        assert len(rows) == min(10, buf.capacity)
        assert (rows.abs().sum(1) > 0).all()                       # no zero rows
        for r in rows:                                             # every row is one of the real ones
            assert (old == r).all(1).any()
    loop.step()                                                    # the loop still runs


def test_lpt_makespan():
    assert lpt_makespan([5, 1, 1, 1], 1) == 8
    assert lpt_makespan([5, 1, 1, 1], 2) == 5                      # bounded by the longest run
    assert lpt_makespan([3, 3, 2, 2, 2], 2) == 7                   # LPT: 3+2+2 | 3+2
    assert lpt_makespan([], 4) == 0


def test_paper_batches_count_each_run_once(ci_params):
    batches = paper_batches(ci_params)
    runs = [r for b in batches for r in b]
    assert len(runs) == len(set(runs))
    n = (len(ci_params.run.methods) + len(ci_params.run.extra_methods)) * len(ci_params.seeds)
    assert len(batches[3]) == n                                    # the second study: every method, Q, seed


def test_training_macs_per_row():
    m = nn.Sequential(nn.Linear(3, 4), nn.SiLU(), nn.Linear(4, 2))
    # forward 12 + 8, weight gradients 12 + 8, input gradient of the second layer only: 8
    assert training_macs_per_row(m, [m[0]]) == 48
    assert training_macs_per_row(m, []) == 60


def test_device_benchmark_runs_on_the_cpu(capsys):
    from rfstudy.bench.device import main

    assert main(["--profile", "ci", "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "denoiser_forward" in out and "cnn_forward" in out and "FAIL" not in out


def test_the_bench_help_gives_one_line_per_benchmark():
    import subprocess
    import sys

    from rfstudy.bench import names

    out = subprocess.run([sys.executable, "-m", "rfstudy.bench", "--help"], capture_output=True, text=True,
                         timeout=60).stdout
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ")}
    assert sorted(lines) == names()
    assert all(len(line.split(None, 1)[1]) > 10 for line in lines.values())   # each with what it measures


def test_the_per_target_sampler_is_faster_than_the_plain_loop_and_draws_the_same():
    """ddpm_plus's sampler (planned rows) against the reference loop through the plain forward:
    the same draws up to float rounding; the speed-up is printed by the benchmark, not asserted
    (a timed test on a shared machine would be noise)."""
    from rfstudy.bench.sampler import time_per_target

    for w in (0.0, 1.5):
        r = time_per_target(q=3, k=4, steps=6, hidden=16, cond_dim=5, guidance_weight=w, repeats=1)
        assert r["max_abs_diff"] < 1e-4 and r["fast_s"] > 0 and r["reference_s"] > 0
        assert r["guided"] == (w != 0)

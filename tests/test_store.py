"""Unit tests of rfstudy.study.store and rfstudy.core.progress on a tiny stand-in loop.

The stand-in (``ToyLoop``) has the ClosedLoop interface and random state in a numpy generator
and a torch generator, so an inexact resume changes its table. Tests of the store against the
real rfstudy.study.runner.ClosedLoop live in tests/test_resume.py.
"""
from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pandas.testing as pdt
import pytest
import torch

from rfstudy.study import store

from rfstudy.study import keys
from rfstudy.core.params import load
from rfstudy.core.progress import RunProgress, resolve_mode

from loop_helpers import Killed, dying_loops


class ToyLoop:
    """A random walk with the ClosedLoop interface: numpy + torch generators and a weight."""

    builds = 0      # how many loops were built (a recompute marker)
    steps = 0       # how many blocks were stepped in this process

    def __init__(self, params, method, n_targets, seed):
        ToyLoop.builds += 1
        self.n_blocks = int(params.system.n_blocks)
        self.gain = float(params.kf.meas_std_angle_deg)        # a parameter that changes numbers
        self.rng = np.random.default_rng([seed, n_targets])
        self.gen = torch.Generator().manual_seed(seed)
        self.w = torch.zeros(3, dtype=torch.float64)
        self.block, self.rows = 0, []

    @property
    def done(self):
        return self.block >= self.n_blocks

    def step(self):
        x = self.rng.standard_normal()
        self.w += torch.randn(3, generator=self.gen, dtype=torch.float64)
        row = {"block": self.block, "x": self.gain * x, "w": float(self.w.sum()),
               "beams": [int(b) for b in self.rng.integers(0, 16, size=2)]}
        self.rows.append(row)
        self.block += 1
        ToyLoop.steps += 1
        return row

    def table(self):
        return pd.DataFrame(self.rows)

    def state_dict(self):
        return {"block": self.block, "rng": self.rng.bit_generator.state,
                "gen": self.gen.get_state(), "w": self.w.clone(),
                "rows": {k: [r[k] for r in self.rows] for k in ("block", "x", "w", "beams")}}

    def load_state_dict(self, s):
        self.block = int(s["block"])
        self.rng.bit_generator.state = s["rng"]
        self.gen.set_state(s["gen"])
        self.w = s["w"].clone()
        cols = s["rows"]
        self.rows = [dict(zip(cols, vals)) for vals in zip(*cols.values())]


class Evil:
    """An arbitrary object: a checkpoint holding one must not be unpickled."""


def killing(after):
    """A make_loop whose loop raises (as if the process died) once ``after`` blocks are done."""
    return dying_loops(ToyLoop, after)


@pytest.fixture
def params():
    return load("ci", **{"system.n_blocks": 20, "system.n_train_blocks": 10,
                         "run.checkpoint_every": 4, "run.keep_checkpoints": 2})


def run(params, root, make=ToyLoop, **kw):
    return store.execute(make, params=params, method="kf", n_targets=3, seed=0, root=root,
                         progress=False, **kw)


def test_plain_run_writes_result_meta_and_no_checkpoints(params, tmp_path, capsys):
    table = run(params, tmp_path)
    d = keys.run_dir(tmp_path, params, "kf", 3, 0)
    assert d.parent == tmp_path / "runs" and d.name.startswith("kf-Q3-s0-")
    assert len(table) == 20 and table["block"].tolist() == list(range(20))
    assert (d / "result.parquet").is_file() and not store.list_checkpoints(d)
    meta = json.loads((d / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["key"] == keys.run_key(params, "kf", 3, 0)
    assert meta["checkpoint_bytes"] > 0 and "torch" in meta["versions"]
    assert table.attrs["store"]["status"] == "computed"
    assert not list(d.glob(".*.tmp")) and not list(d.glob(".tmp-*"))


def test_interrupted_run_resumes_exactly(params, tmp_path, capsys):
    reference = run(params, tmp_path / "ref")
    with pytest.raises(Killed):
        run(params, tmp_path / "cut", make=killing(after=10))
    d = keys.run_dir(tmp_path / "cut", params, "kf", 3, 0)
    # checkpoints at 4 and 8; only the newest keep_checkpoints = 2 remain
    assert [b for b, _ in store.list_checkpoints(d)] == [8, 4]
    ToyLoop.steps = 0
    resumed = run(params, tmp_path / "cut")
    assert ToyLoop.steps == 12                       # blocks 8..19 only
    assert resumed.attrs["store"]["resumed_from"] == 8
    pdt.assert_frame_equal(resumed, reference, check_exact=True)
    assert "resumed from ckpt-8.pt" in capsys.readouterr().err


def test_pruning_keeps_newest(params, tmp_path):
    with pytest.raises(Killed):
        run(params.with_overrides(**{"run.keep_checkpoints": 1}), tmp_path, make=killing(after=19))
    d = next((tmp_path / "runs").iterdir())
    assert [b for b, _ in store.list_checkpoints(d)] == [16]


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage"])
def test_damaged_newest_checkpoint_is_reported_and_skipped(params, tmp_path, capsys, damage):
    reference = run(params, tmp_path / "ref")
    with pytest.raises(Killed):
        run(params, tmp_path / "cut", make=killing(after=10))
    d = keys.run_dir(tmp_path / "cut", params, "kf", 3, 0)
    path = store.checkpoint_path(d, 8)
    raw = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a checkpoint" * 10)
    else:  # flip one byte inside the payload: the zip may still read, the checksum must not
        env = torch.load(path, weights_only=True)
        payload = bytearray(env["payload"].numpy().tobytes())
        payload[len(payload) // 2] ^= 0xFF
        env["payload"] = torch.frombuffer(payload, dtype=torch.uint8)
        torch.save(env, path)
    capsys.readouterr()
    resumed = run(params, tmp_path / "cut")
    err = capsys.readouterr().err
    assert "ckpt-8.pt" in err and "skipping checkpoint" in err
    assert "resumed from ckpt-4.pt" in err
    pdt.assert_frame_equal(resumed, reference, check_exact=True)
    assert "skipping checkpoint ckpt-8.pt" in (d / "run.log").read_text()


def test_foreign_and_all_invalid_checkpoints_start_afresh(params, tmp_path, capsys):
    reference = run(params, tmp_path / "ref")
    d = keys.run_dir(tmp_path / "cut", params, "kf", 3, 0)
    d.mkdir(parents=True)
    loop = ToyLoop(params, "kf", 3, 0)
    for _ in range(4):
        loop.step()
    store.save_checkpoint(store.checkpoint_path(d, 4), loop.state_dict(), key="0" * 16, block=4)
    store.checkpoint_path(d, 8).write_bytes(b"")
    (d / ".ckpt-12.pt.tmp").write_bytes(b"half a write")
    ToyLoop.steps = 0
    table = run(params, tmp_path / "cut")
    err = capsys.readouterr().err
    assert "ckpt-4.pt: foreign checkpoint" in err and "ckpt-8.pt: unreadable" in err
    assert "starting afresh" in err and "interrupted write .ckpt-12.pt.tmp" in err
    assert ToyLoop.steps == 20
    pdt.assert_frame_equal(table, reference, check_exact=True)


def test_checkpoint_loads_with_weights_only_and_rejects_pickled_objects(tmp_path):
    path = tmp_path / "ckpt-1.pt"
    torch.save({"format": store.FORMAT, "key": "k", "block": 1, "sha256": "", "payload": Evil()}, path)
    with pytest.raises(store.CheckpointError, match="unreadable"):
        store.load_checkpoint(path, key="k")
    state = {"a": torch.arange(3), "b": {"c": 1.5, "d": [1, "x"]}}
    store.save_checkpoint(path, state, key="k", block=1)
    block, back = store.load_checkpoint(path, key="k")
    assert block == 1 and torch.equal(back["a"], state["a"]) and back["b"] == state["b"]


def test_reuse_and_force(params, tmp_path, capsys):
    first = run(params, tmp_path)
    ToyLoop.builds = ToyLoop.steps = 0
    capsys.readouterr()
    again = run(params, tmp_path)
    assert ToyLoop.builds == 0 and ToyLoop.steps == 0
    assert again.attrs["store"]["status"] == "reused" and "reused kf-Q3-s0-" in capsys.readouterr().err
    pdt.assert_frame_equal(again, first, check_exact=True)
    forced = run(params, tmp_path, force=True)
    assert ToyLoop.steps == 20 and forced.attrs["store"]["status"] == "computed"
    pdt.assert_frame_equal(forced, first, check_exact=True)


def test_key_changes_only_with_what_matters(params):
    k = keys.run_key(params, "kf", 3, 0)
    same = {"seeds": [5, 6], "scene.q_values": [3, 15], "run.methods": ["kf"],
            "run.checkpoint_every": 2, "run.keep_checkpoints": 5, "scene.n_targets": 5,
            "ddpm.hidden": 64, "vae.hidden": 64, "cnn.lr": 0.1}          # not read by kf
    for dotted, value in same.items():
        assert keys.run_key(params.with_overrides(**{dotted: value}), "kf", 3, 0) == k, dotted
    changed = {"kf.meas_std_angle_deg": 3.0, "system.n_blocks": 21, "clutter.ar_coef": 0.9,
               "doa.music_grid": 1024}
    for dotted, value in changed.items():
        assert keys.run_key(params.with_overrides(**{dotted: value}), "kf", 3, 0) != k, dotted
    assert keys.run_key(params, "kf", 3, 1) != k and keys.run_key(params, "kf", 6, 0) != k
    assert keys.run_key(params, "music", 3, 0) != k
    # the learned methods key on their own sections and the VAE's
    kd = keys.run_key(params, "ddpm", 3, 0)
    assert keys.run_key(params.with_overrides(**{"vae.hidden": 64}), "ddpm", 3, 0) != kd
    assert keys.run_key(params.with_overrides(**{"kf.meas_std_angle_deg": 3.0}), "ddpm", 3, 0) == kd
    kc = keys.run_key(params, "cnn", 3, 0)
    assert keys.run_key(params.with_overrides(**{"ddpm.hidden": 64}), "cnn", 3, 0) == kc
    assert keys.run_key(params.with_overrides(**{"cnn.device": "cpu"}), "cnn", 3, 0) != kc
    assert keys.run_key(params.with_overrides(**{"ddpm.device": "cpu"}), "cnn", 3, 0) == kc
    assert keys.run_key(params.with_overrides(**{"cnn.device": "cpu"}), "kf", 3, 0) == k
    # the map is derived from the trackers' declared sections
    assert keys.section_readers() == {"cnn": {"cnn"}, "ddpm": {"ddpm"}, "kf": {"kf"}, "vae": {"ddpm", "cnn"},
                                       "stonesoup": {"stonesoup_gnn", "stonesoup_jpda"},
                                       "ddpm_plus": {"ddpm_plus"}, "cnn_plus": {"cnn_plus"},
                                       "plus": {"ddpm_plus", "cnn_plus"},                  # their shared rows
                                       "cv": {"cv", "genie_cv", "ddpm_plus", "cnn_plus"},   # their rows are cv tracks
                                       "optim": {"ddpm", "cnn", "ddpm_plus", "cnn_plus"}}   # every learned model's Adam
    # the shared section of ddpm_plus and cnn_plus keys both; each model's own section only its model
    kp, kn = keys.run_key(params, "ddpm_plus", 3, 0), keys.run_key(params, "cnn_plus", 3, 0)
    adam = params.with_overrides(**{"optim.adam": "foreach"})
    assert keys.run_key(adam, "ddpm_plus", 3, 0) != kp and keys.run_key(adam, "cnn_plus", 3, 0) != kn
    assert keys.run_key(adam, "kf", 3, 0) == k
    shared = params.with_overrides(**{"plus.gate_deg": 2.0})
    assert keys.run_key(shared, "ddpm_plus", 3, 0) != kp and keys.run_key(shared, "cnn_plus", 3, 0) != kn
    assert keys.run_key(shared, "kf", 3, 0) == k
    own = params.with_overrides(**{"cnn_plus.kernel_size": 5})
    assert keys.run_key(own, "ddpm_plus", 3, 0) == kp and keys.run_key(own, "cnn_plus", 3, 0) != kn
    # the Stone Soup trackers key on their section, the others do not
    kg = keys.run_key(params, "stonesoup_gnn", 3, 0)
    assert keys.run_key(params.with_overrides(**{"stonesoup.gate_prob": 0.9}), "stonesoup_gnn", 3, 0) != kg
    assert keys.run_key(params.with_overrides(**{"kf.meas_std_angle_deg": 3.0}), "stonesoup_gnn", 3, 0) == kg
    assert keys.run_key(params.with_overrides(**{"stonesoup.gate_prob": 0.9}), "kf", 3, 0) == k
    assert keys.run_key(params.with_overrides(**{"run.extra_methods": []}), "kf", 3, 0) == k
    assert keys.known_methods() == set(__import__("rfstudy.trackers").trackers.METHODS)
    # an unknown (sixth) method keys on every section
    ku = keys.run_key(params, "sixth", 3, 0)
    assert keys.run_key(params.with_overrides(**{"kf.meas_std_angle_deg": 3.0}), "sixth", 3, 0) != ku
    assert keys.code_version().startswith(__import__("rfstudy").__version__ + "+")


def test_changed_parameter_recomputes_only_affected_runs(params, tmp_path):
    for method in ("kf", "ddpm"):
        store.execute(ToyLoop, params=params, method=method, n_targets=3, seed=0, root=tmp_path,
                      progress=False)
    changed = params.with_overrides(**{"kf.meas_std_angle_deg": 4.0})
    status = {m: store.execute(ToyLoop, params=changed, method=m, n_targets=3, seed=0,
                               root=tmp_path, progress=False).attrs["store"]["status"]
              for m in ("kf", "ddpm")}
    assert status == {"kf": "computed", "ddpm": "reused"}


def test_zero_argument_factory(params, tmp_path):
    t = store.execute(lambda: ToyLoop(params, "kf", 3, 0), params=params, method="kf",
                      n_targets=3, seed=0, root=tmp_path, progress=False)
    pdt.assert_frame_equal(t, run(params, tmp_path / "b"), check_exact=True)


def test_progress_log_lines_and_modes():
    buf = io.StringIO()
    assert resolve_mode("auto", buf) == "log"        # not a terminal
    with pytest.raises(ValueError, match="unknown progress mode"):
        resolve_mode("fancy")
    bar = RunProgress(100, "kf Q=3 seed=0", initial=20, mode="log", every=20, stream=buf)
    for _ in range(80):
        bar.update()
    bar.close()
    lines = buf.getvalue().splitlines()
    assert len(lines) == 4 and lines[0].startswith("[kf Q=3 seed=0] block 40/100 (40.0%)")
    assert "blocks/s" in lines[-1] and "ETA 0:00:00" in lines[-1]
    off = io.StringIO()
    p = RunProgress(10, "x", mode="off", stream=off)
    p.update(10)
    assert off.getvalue() == ""


def test_progress_bar_mode_writes_a_tqdm_bar():
    buf = io.StringIO()
    with RunProgress(10, "ddpm Q=9 seed=1", mode="bar", stream=buf) as bar:
        bar.update(10)
    out = buf.getvalue()
    assert "ddpm Q=9 seed=1" in out and "10/10" in out and "block/s" in out


def test_force_token_recomputes_once_per_token(params, tmp_path, monkeypatch):
    run(params, tmp_path)
    monkeypatch.setenv(store.FORCE_ENV, "regen-1")
    assert run(params, tmp_path).attrs["store"]["status"] == "computed"   # first call under the token
    assert run(params, tmp_path).attrs["store"]["status"] == "reused"     # a later notebook
    monkeypatch.setenv(store.FORCE_ENV, "1")
    assert run(params, tmp_path).attrs["store"]["status"] == "computed"   # plain force: always
    monkeypatch.setenv(store.FORCE_ENV, "0")
    assert run(params, tmp_path).attrs["store"]["status"] == "reused"


def test_state_that_does_not_fit_is_skipped(params, tmp_path, capsys):
    d = keys.run_dir(tmp_path, params, "kf", 3, 0)
    d.mkdir(parents=True)
    key = keys.run_key(params, "kf", 3, 0)
    store.save_checkpoint(store.checkpoint_path(d, 4), {"block": 4}, key=key, block=4)
    table = run(params, tmp_path)
    err = capsys.readouterr().err
    assert "skipping checkpoint ckpt-4.pt: does not load into this loop" in err
    assert "starting afresh" in err and len(table) == 20


def test_inventory_lists_finished_and_partial_runs(params, tmp_path):
    run(params, tmp_path)
    with pytest.raises(Killed):
        store.execute(killing(after=10), params=params, method="music", n_targets=3, seed=1,
                      root=tmp_path, progress=False)
    inv = store.inventory(tmp_path).set_index("method")
    assert inv.loc["kf", "status"] == "finished" and inv.loc["kf", "compute_s"] >= 0
    assert inv.loc["music", "status"] == "partial" and inv.loc["music", "newest_checkpoint"] == 8
    assert inv.loc["music", "seed"] == 1 and inv.loc["kf", "Q"] == 3

"""Offline pre-training of ``ddpm_plus`` / ``cnn_plus`` and the echo-free rank prior: everything
these trackers need from simulated scenes, with the per-process caches, in the study layer
(the trackers in :mod:`rfstudy.trackers.plus` never simulate).

* :func:`prepare`: gives a tracker its pre-trained weights, rehearsal rows and rank prior
  (:func:`rfstudy.study.closed_loop.build_tracker` calls it for the methods of its ``PREPARE``);
* :func:`simulate_rows`: per-target training rows of scenes of seeds ``pretrain_seed + i``
  (disjoint from every evaluation seed: the profile validation says so);
* :func:`rollout_rows`: rows of the tracker's own closed loop (DAgger-style, ``pretrain_rollouts``);
* :func:`pretrained`: the pre-trained model of a section and Q, trained once per process, and
  once per results folder inside :func:`shared_in` (the store's runs: every Dask worker and
  notebook of one ``regenerate`` loads the first one's file instead of training it again);
* :func:`rank_prior`: the mean q-th target in angle order over ``prior_scenes`` trajectories;
* :func:`pretraining_costs`: what the pre-training cost in this process (notebook 07).

The pre-trained weights depend only on the parameters and Q, not on the evaluation seed, so
every seed starts from the same model.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pandas as pd
import torch

from rfstudy.core import envvars, runtime, safeio
from rfstudy.core.types import Observation, Prediction
from rfstudy.estimators.beams import BeamSelector
from rfstudy.estimators.features import distance_to_rho, rho_to_distance, state_bounds
from rfstudy.models import adam, generator, train_epochs
from rfstudy.sim.scene import BlockWalk, Scene
from rfstudy.trackers.plus.components import FrozenNorm, assign_truth
from rfstudy.trackers.plus.history import CVHistory
from rfstudy.trackers.plus.rows import pack_rows, perturb, sorted_label_rows, training_rows, unpack_rows
from rfstudy.trackers.plus.tracker import PlusTracker

#: the rows of simulate_rows depend on these keys of section plus only
_FEATURE_KEYS = ("subspace", "recurrent", "base_tracker", "history_blocks", "residual", "gate_deg", "prior_noise_deg", "prior_noise_m", "prior_correlation",
                 "pretrain_scenes", "pretrain_seed", "pretrain_blocks")
_PRIOR_CACHE: dict[str, np.ndarray] = {}
_ROWS_CACHE: dict[str, tuple] = {}
_MODEL_CACHE: dict[str, dict] = {}
#: the folders of :func:`shared_in` (innermost last)
_SHARED: list[Path] = []
SHARED_DIR = "pretrained"      # <results root>/pretrained/<section>-Q<q>-<hash>.pt
_FORMAT = 1                    # the shared file's layout; bump when it changes


def prepare(tracker: PlusTracker) -> None:
    """Give a ``ddpm_plus`` / ``cnn_plus`` tracker what it needs from simulated scenes before its
    first block (:func:`rfstudy.study.closed_loop.build_tracker` calls this): the pre-trained
    weights (``pretrain_scenes`` > 0), the rehearsal rows (``rehearsal_rows`` > 0) and the rank
    prior of its echo gate (``validate_echo``)."""
    p, params, q = tracker.plus, tracker.params, tracker.n_targets
    if p.pretrain_scenes > 0:
        tracker.load_pretrained(pretrained(tracker))
        if p.rehearsal_rows > 0:
            (c, x, _), _ = pretrain_rows(params, q)
            tracker.rehearse(c, x)
    if p.validate_echo:
        tracker.gate.prior_rows = rank_prior(params, q)


_MODELS = ("ddpm_plus", "cnn_plus")


def _tree(params, drop=()) -> dict:
    """The parameter tree without the run bookkeeping, the paper's models, the Q values and ``drop``."""
    tree = params.to_dict()
    for k in ("profile", "seeds", "run", "kf", "vae", "ddpm", "cnn") + tuple(drop):
        tree.pop(k, None)
    tree.get("scene", {}).pop("q_values", None)
    tree.get("scene", {}).pop("n_targets", None)
    return tree


def section_key(params, section: str, n_targets: int) -> str:
    """What the pre-trained model of ``section`` depends on: its own section, the shared ``plus``
    and the simulation (everything but the run bookkeeping and the other model's section)."""
    others = tuple(s for s in _MODELS if s != section)
    return json.dumps({"section": section, "Q": int(n_targets), "p": _tree(params, others)}, sort_keys=True, default=str)


def simulate_rows(params, n_targets: int, seeds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-target training rows of the scenes ``seeds`` (the feature options of section ``plus``):
    ``(conditioners (R, d_c), residual targets (R, 3), bases (R, 3))`` in physical units.

    Each scene runs ``system.n_blocks`` blocks (``plus.pretrain_blocks`` when positive); the
    beams of block l follow ``beams.policy`` on the noisy truth of block l (the loop's beams come
    from the tracker's own prediction of block l)."""
    p = params.plus
    bounds = state_bounds(params)
    d_range = np.log(bounds["d_max"] / bounds["d_min"])
    selector = BeamSelector(params)
    n_blocks = int(p.pretrain_blocks) if p.pretrain_blocks > 0 else int(params.system.n_blocks)
    if p.base_tracker == "cv":
        rows = [history_rows(params, n_targets, int(seed), n_blocks) for seed in seeds]
        return tuple(np.concatenate([r[i] for r in rows]) for i in range(3))
    conds, targets, bases = [], [], []
    for seed in seeds:
        walk = BlockWalk(params, n_targets, seed=int(seed))
        rng = np.random.default_rng([int(seed), 7])
        prev = walk.scene.truth()
        for l in range(n_blocks):
            truth = walk.scene.truth()
            rho_t = distance_to_rho(truth.distances, **bounds)
            if l > 0:
                noisy = perturb(rng, truth.angles, rho_t, *p.prior_noise_deg, p.prior_noise_m, d_range, n=1)[0]
                guess = Prediction(noisy[0], rho_to_distance(noisy[1], **bounds))   # one sample (K = 1)
                policy = params.beams.policy if p.pretrain_beams == "policy" else p.pretrain_beams
                walk.steer(selector.next_beams(policy, guess, guess, fixed=walk.beams, rng=rng)[0])
            blk, nxt = walk.next()                                           # streams [seed, 1|2, l]
            obs = blk.observation(True)
            c, base, _ = training_rows(params, obs, prev, rng)
            x = pack_rows(nxt.angles, distance_to_rho(nxt.distances, **bounds))
            if not p.recurrent:                       # label of row q: the truth assigned to estimate q
                x = x[assign_truth(unpack_rows(base)[0], nxt)]
            conds.append(c)
            targets.append(x - base if p.residual else x)
            bases.append(base)
            prev = truth
    return np.concatenate(conds), np.concatenate(targets), np.concatenate(bases)


def history_rows(params, n_targets: int, seed: int, n_blocks: int):
    """The rows of ``base_tracker: cv`` (:class:`rfstudy.trackers.plus.history.CVHistory`) of one
    pre-training scene, as in a run: the cv filter on the detections of every block, moving on
    from the truth in the first ``system.n_train_blocks`` blocks (started on the truth of block
    0), the beams of block l+1 chosen by ``beams.policy`` on the filter's prediction (the
    rows never depend on the model, so these are the tracker's own inputs: no exposure bias).
    Labels: the true target of block l+1 assigned (on angle) to each track."""
    p = params.plus
    bounds = state_bounds(params)
    selector = BeamSelector(params)
    policy = params.beams.policy if p.pretrain_beams == "policy" else p.pretrain_beams
    n_train = int(params.system.n_train_blocks)
    hist = CVHistory(params, n_targets, window=p.history_blocks, bounds=bounds, seed=seed)
    walk = BlockWalk(params, n_targets, seed=seed)
    rng = np.random.default_rng([seed, 7])
    conds, targets, bases = [], [], []
    for l in range(n_blocks):
        blk, nxt = walk.next()                                           # streams [seed, 1|2, l]
        obs = Observation(block=l, echo=blk.echo, transmit=blk.transmit, beams=blk.beams, powers=blk.powers,
                          training=l < n_train, truth=blk.truth)
        c, base = hist.observe(obs, blk.vectors)
        x = pack_rows(nxt.angles, distance_to_rho(nxt.distances, **bounds))[assign_truth(unpack_rows(base)[0], nxt)]
        conds.append(c)
        targets.append(x - base if p.residual else x)
        bases.append(base)
        walk.steer(selector.next_beams(policy, hist.prediction(), nxt, fixed=walk.beams, rng=rng)[0])
    return np.concatenate(conds), np.concatenate(targets), np.concatenate(bases)


def rank_prior(params, n_targets: int) -> np.ndarray:
    """The echo-free rank prior ``(Q, 3)`` (packed rows): the mean over every block of
    ``plus.prior_scenes`` simulated scenes (seeds ``pretrain_seed + i``, disjoint from the
    evaluation seeds; trajectories only, no echo, ``system.n_blocks`` blocks each) of the q-th
    target in angle order (sin, cos and rho(d) averaged). For targets spread uniformly over the
    sector this is the ``grid`` reference of rfstudy.study.diagnostics, with the distances the
    scene model implies; cached per process."""
    p = params.plus
    tree = {"section": "prior", "Q": int(n_targets), "p": _tree(params, _MODELS + ("plus",))}   # model-free
    key = json.dumps({"prior": [int(p.prior_scenes), int(p.pretrain_seed)], **tree}, sort_keys=True, default=str)
    if key not in _PRIOR_CACHE:
        bounds = state_bounds(params)
        total, n = np.zeros((int(n_targets), 3)), 0
        for i in range(int(p.prior_scenes)):
            scene = Scene(params, n_targets, seed=int(p.pretrain_seed) + i)
            for _ in range(int(params.system.n_blocks)):
                t = scene.truth()
                total += sorted_label_rows(pack_rows(t.angles, distance_to_rho(t.distances, **bounds)), n_targets)[0]
                n += 1
                scene.advance()
        _PRIOR_CACHE[key] = total / max(n, 1)
    return _PRIOR_CACHE[key].copy()


def pretrain_rows(params, n_targets: int):
    """Cached :func:`simulate_rows` over the pre-training seeds, with its wall time [s]."""
    p = params.plus
    seeds = [int(p.pretrain_seed) + i for i in range(int(p.pretrain_scenes))]
    # the rows depend on the feature options and the simulation, not on the model: share them
    tree = {"section": "rows", "Q": int(n_targets), "p": _tree(params, _MODELS + ("plus",))}
    tree["p"]["feat"] = {k: params.plus[k] for k in _FEATURE_KEYS}
    key = json.dumps(tree, sort_keys=True, default=str)
    if key not in _ROWS_CACHE:
        t0 = time.perf_counter()
        rows = simulate_rows(params, n_targets, seeds)
        _ROWS_CACHE.clear()                      # keep one set: the rows of a few scenes are large
        _ROWS_CACHE[key] = (rows, time.perf_counter() - t0)
    return _ROWS_CACHE[key]


def rollout_rows(tracker: PlusTracker, seeds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the tracker's own closed loop (DAgger-style, ``pretrain_rollouts``): ``tracker``
    (holding the weights of the pre-training so far) tracks each scene of ``seeds`` in inference
    mode from the truth of block 0, its beams following ``beams.policy`` on its own prediction;
    row q of block l is its conditioner of that block with the label of the true target of block
    l+1 assigned (on angle) to its base row q. So the model learns from the priors it produces
    itself (errors that grow, tracks that are lost), not only from truth plus random error."""
    params, p = tracker.params, tracker.plus
    bounds = state_bounds(params)
    selector = BeamSelector(params)
    n_blocks = int(p.pretrain_blocks) if p.pretrain_blocks > 0 else int(params.system.n_blocks)
    conds, targets, bases = [], [], []
    for seed in seeds:
        walk = BlockWalk(params, tracker.n_targets, seed=int(seed))
        rng = np.random.default_rng([int(seed), 8])
        tracker.reset_tracks()
        for l in range(n_blocks):
            blk, nxt = walk.next()
            first = l == 0                                   # tracks start from the truth of block 0
            tracker.observe(blk.observation(first))
            if not first:
                c, base = tracker.rows()
                x = pack_rows(nxt.angles, distance_to_rho(nxt.distances, **bounds))[assign_truth(unpack_rows(base)[0], nxt)]
                conds.append(c.copy())
                targets.append(x - base if p.residual else x)
                bases.append(base.copy())
            walk.steer(selector.next_beams(params.beams.policy, tracker.predict(), nxt, fixed=walk.beams, rng=rng)[0])
    tracker.reset_tracks()
    return np.concatenate(conds), np.concatenate(targets), np.concatenate(bases)


def pretrained(tracker: PlusTracker) -> dict[str, Any]:
    """The pre-trained weights and normalisers of ``tracker``'s section and Q (trained on the
    first call in this process, then cached): ``pretrain_epochs`` epochs over the rows of
    :func:`pretrain_rows`, then ``pretrain_rollouts`` rounds of :func:`rollout_rows` on new scenes.

    Inside :func:`shared_in` the model is also shared through a file of the results folder: the
    first process to need it trains it under the file's lock and writes it atomically; every other
    process (another Dask worker, a later notebook, a resumed run) waits for that lock and loads
    the file. The file is named by everything the weights depend on (:func:`shared_identity`), so
    it is loaded only where training would give the same bits."""
    key = section_key(tracker.params, tracker.section, tracker.n_targets)
    if key not in _MODEL_CACHE:
        folder = _SHARED[-1] if _SHARED else None
        _MODEL_CACHE[key] = _pretrain(tracker) if folder is None else _shared(folder, key, tracker)
    return _MODEL_CACHE[key]


@contextmanager
def shared_in(root) -> Iterator[None]:
    """Share the models that :func:`pretrained` trains inside this block through
    ``root/pretrained/`` (:func:`rfstudy.study.executor` runs every run of the store inside it).
    Under ``RFSTUDY_FORCE=1`` (recompute on every call) nothing is shared."""
    share = envvars.force() not in envvars.FORCE_ALWAYS
    if share:
        _SHARED.append(Path(root) / SHARED_DIR)
    try:
        yield
    finally:
        if share:
            _SHARED.pop()


def shared_identity(tracker: PlusTracker, key: str) -> str:
    """What a shared pre-trained model depends on, as JSON: :func:`section_key`, the code of the
    method's run (:func:`rfstudy.study.keys.run_code_version`), the pinned arithmetic, torch's
    threads and the device (both change the training's float rounding) and the token of
    ``regenerate --force`` (a forced regenerate trains each model once, afresh)."""
    from rfstudy.study import keys

    return json.dumps({"section_key": key, "code": keys.run_code_version(tracker.section),
                       "arithmetic": runtime.arithmetic(), "torch_threads": torch.get_num_threads(),
                       "device": str(tracker.device), "force": envvars.force()},
                      sort_keys=True, default=str)


def _shared(folder: Path, key: str, tracker: PlusTracker) -> dict[str, Any]:
    """The model of ``key`` from ``folder``, trained and written there first if missing."""
    ident = shared_identity(tracker, key)
    name = f"{tracker.section}-Q{int(tracker.n_targets)}-{hashlib.sha256(ident.encode()).hexdigest()[:16]}"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.pt"
    with safeio.lock(folder / f"{name}.lock"):
        entry = _read_shared(path, ident)
        if entry is None:
            entry = _pretrain(tracker)
            payload = {"format": _FORMAT, "identity": ident, **entry}
            safeio.atomic_write(path, lambda f: torch.save(payload, f))
    return entry


def _read_shared(path: Path, ident: str) -> dict[str, Any] | None:
    """The entry of a shared file, or None when there is none; a file that cannot be read or
    names another identity (or anything but a file there) is set aside as the store sets aside
    its bad files (``<name>.bad-<UTC time>``), reported in one line on stderr and trained again."""
    if not os.path.lexists(path):
        return None
    try:
        if not path.is_file() or path.is_symlink():
            raise ValueError("not a file")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(blob, dict) or blob.get("format") != _FORMAT or blob.get("identity") != ident:
            raise ValueError("it holds another model (format or identity differ)")
    except Exception as exc:      # a truncated, corrupt or foreign file: train again
        aside = safeio.set_aside(path)
        print(f"warning: pre-trained model {path}: unusable ({type(exc).__name__}: {exc}); set aside as "
              f"{aside.name}, training it again", file=sys.stderr, flush=True)
        return None
    return {k: v for k, v in blob.items() if k not in ("format", "identity")}


def _pretrain(tracker: PlusTracker) -> dict[str, Any]:
    """Train the pre-trained model of ``tracker``'s section and Q (:func:`pretrained`)."""
    params, m, p, n_targets = tracker.params, tracker.m, tracker.plus, tracker.n_targets
    t0 = time.perf_counter()
    (c, x, _), sim_s = pretrain_rows(params, n_targets)
    s_model, s_gen = (int(s) for s in np.random.SeedSequence([int(p.pretrain_seed), 16]).generate_state(2))
    model = tracker.fresh_model(s_model)
    eps = params.features.ema_eps
    norm_c, norm_x = FrozenNorm(tracker.cond_dim, eps), FrozenNorm(3, eps)
    norm_c.fit(c)
    norm_x.fit(x)
    opt = adam(model.parameters(), lr=m.lr, kind=params.optim.adam)
    gen = generator(s_gen, tracker.device)
    tensor = lambda a: torch.as_tensor(a, dtype=torch.float32, device=tracker.device)  # noqa: E731
    loss = lambda xb, cb: tracker.loss(model, xb, cb, gen)  # noqa: E731
    model.train()
    losses = train_epochs(loss, opt, [tensor(norm_x(x)), tensor(norm_c(c))], epochs=int(p.pretrain_epochs),
                          batch_size=int(m.batch_size), generator=gen)
    rollout_s = 0.0
    for r in range(int(p.pretrain_rollouts)):   # DAgger-style rounds on the model's own priors
        t_r = time.perf_counter()
        seeds = [int(p.pretrain_seed) + (r + 1) * int(p.pretrain_scenes) + i
                 for i in range(int(p.pretrain_scenes))]          # new scenes each round
        roller = type(tracker)(params, n_targets, seed=seeds[0], bare=True)
        roller.model, roller.norm_c, roller.norm_x = model, norm_c, norm_x
        c_r, x_r, _ = rollout_rows(roller, seeds)
        c, x = np.concatenate([c, c_r]), np.concatenate([x, x_r])
        model.train()
        losses = train_epochs(loss, opt, [tensor(norm_x(x)), tensor(norm_c(c))], epochs=int(p.pretrain_epochs),
                              batch_size=int(m.batch_size), generator=gen)
        rollout_s += time.perf_counter() - t_r
    return {"model": {k: v.detach().clone() for k, v in model.state_dict().items()},
            "norm_c": norm_c.state_dict(), "norm_x": norm_x.state_dict(),
            "simulate_s": sim_s, "train_s": time.perf_counter() - t0 - rollout_s,
            "rollout_s": rollout_s, "rows": int(len(c)),
            "loss": float(losses[-1]) if losses else float("nan")}


def pretraining_costs() -> pd.DataFrame:
    """What the pre-training cost in this process, one row per pre-trained model: section, Q,
    rows, simulate_s, train_s, rollout_s (wall clock) and the last loss."""
    return pd.DataFrame([{"section": json.loads(k)["section"], "Q": json.loads(k)["Q"],
                          **{kk: v[kk] for kk in ("rows", "simulate_s", "train_s", "rollout_s", "loss")}}
                         for k, v in _MODEL_CACHE.items()],
                        columns=["section", "Q", "rows", "simulate_s", "train_s", "rollout_s", "loss"])

"""The notebooks' studies: helpers that run the library's algorithms on small, fixed set-ups and
return tidy tables for the figures. Nothing here is part of Algorithm 1; the algorithms live in
the modules below (rfstudy.sim.scene, rfstudy.estimators.doa, rfstudy.trackers, rfstudy.study.loop).

* :func:`echo_views` (notebook 01): one block's echo with and without targets and clutter.
* :func:`block_snapshot` (notebook 01b): MUSIC / ESPRIT on one block under several offsets.
* :func:`observations`, :func:`drive`, :func:`guidance_sweep`, :func:`sampler_sweep`,
  :func:`prediction_table`, :func:`truth_table` (notebooks 02-03): a tracker over blocks with fixed beams.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
import torch

from rfstudy.study import loop

from rfstudy.estimators import metrics

from rfstudy.core import seeds
from rfstudy.sim.array import codebook_angles, steering
from rfstudy.estimators.doa import estimate_targets, music_spectrum
from rfstudy.sim.echo import equal_powers
from rfstudy.sim.scene import BlockWalk, Scene, initial_beams, simulate_block
from rfstudy.core.types import Observation, Prediction, TargetState


def _block0_beams(params, seed: int) -> np.ndarray:
    """The initial beams of a study's block (``system.initial_beams``; random from ``[seed, 3]``)."""
    return np.asarray(initial_beams(params, seeds.random_beams_generator(seed)))


# One block's echo in the views of notebook 01 ----------------------------------------------------
def echo_views(params, *, seed: int, n_targets: int | None = None, offset_db: float = 40.0) -> dict[str, Any]:
    """Block 0's echo (N_r, N) under the spread initial beams, in the views of notebook 01.

    Returns a dict: ``echoes``, a dict of views ``without targets`` (clutter + noise), ``with
    targets`` (the profile's reflectivity offset), ``with targets, +X dB`` (offset raised by
    ``offset_db``) and ``targets + noise, +X dB`` (no clutter); ``transmit`` X (N_t, N); the true
    ``angles`` [rad] and ``dopplers`` [Hz] of block 0, (Q,); ``boosted`` (the "+X dB" label).
    Every view uses the same symbols ``[seed, 1, 0]`` and noise ``[seed, 2, 0]``.
    """
    sy = params.system
    beams = _block0_beams(params, seed)
    loud = params.with_overrides(**{"system.reflectivity_offset_db": sy.reflectivity_offset_db + offset_db})
    base, boosted = Scene(params, n_targets, seed=seed), Scene(loud, n_targets, seed=seed)
    blk = simulate_block(base, beams, equal_powers(params, beams.size))
    X = blk.transmit

    def noise():                                      # the same noise draw in every view
        return seeds.block_generators(seed, 0)[1]

    tag = f"{sy.reflectivity_offset_db + offset_db:+g} dB"
    ang, _, dop = base.target_scatterers()
    return dict(
        echoes={"without targets": base.echo(X, rng=noise(), targets=False),
                "with targets": blk.echo,
                f"with targets, {tag}": boosted.echo(X, rng=noise()),
                f"targets + noise, {tag}": boosted.echo(X, rng=noise(), clutter=False)},
        transmit=X, angles=ang, dopplers=dop, boosted=tag)


# One block as a classical estimator sees it (notebook 01b) --------------------------------------
def block_snapshot(params, *, seed: int, block: int = 0, extra_offsets_db=(0.0, 40.0), grid: int | None = None):
    """MUSIC pseudo-spectrum and MUSIC/ESPRIT estimates of one block under several reflectivity offsets.

    For each extra offset Delta (added to ``system.reflectivity_offset_db``) the same scene (seed),
    initial beams, probing symbols and noise draws (:class:`rfstudy.sim.scene.BlockWalk`) are used,
    so the views differ only by the target strength. Returns a dict of tidy DataFrames:

    * ``spectrum``: case, offset_db, theta_deg, music_db (pseudo-spectrum, dB over its median);
      also ``music_db_targets`` (the same on the target-only echo, no clutter, no noise);
    * ``estimates``: case, offset_db, method (music | esprit), theta_deg, distance_m;
    * ``truth``: case, offset_db, target, type, theta_deg, distance_m, snr_db (integrated target
      SNR under the block's beams);
    * ``beams``: case, offset_db, beam (codebook index), theta_deg (its steering direction);
    * ``scores``: case, offset_db, method, rsse_angle_deg, rsse_distance_m (by assignment), gospa;
    * ``power``: case, offset_db, component (targets | clutter | noise), dbm (per antenna per slot).
    """
    rows = {k: [] for k in ("spectrum", "estimates", "truth", "beams", "scores", "power")}
    sy = params.system
    grid = int(params.doa.music_grid if grid is None else grid)
    for extra in extra_offsets_db:
        offset = sy.reflectivity_offset_db + float(extra)
        P = params.with_overrides(**{"system.reflectivity_offset_db": offset})
        case = f"offset {offset:+.0f} dB"
        walk = BlockWalk(P, seed=seed, beams=_block0_beams(P, seed))
        scene, beams = walk.scene, walk.beams
        for _ in range(int(block)):
            walk.advance()
        blk = walk.simulate(target_echo=True)
        R, X, truth = blk.echo, blk.transmit, blk.truth
        Q = truth.angles.size
        theta, Pm = music_spectrum(R, Q, grid=grid)
        _, Pt = music_spectrum(blk.target_echo, Q, grid=grid)
        keep = np.abs(theta) <= np.pi / 2 * 0.999
        rows["spectrum"].append(pd.DataFrame({
            "case": case, "offset_db": offset, "theta_deg": np.degrees(theta[keep]),
            "music_db": 10 * np.log10(Pm[keep] / np.median(Pm[keep])),
            "music_db_targets": 10 * np.log10(Pt[keep] / np.median(Pt[keep]))}))
        for method in ("music", "esprit"):
            est = estimate_targets(R, X, Q, P, method=method)
            rows["estimates"].append(pd.DataFrame({"case": case, "offset_db": offset, "method": method,
                                                   "theta_deg": np.degrees(est.angles),
                                                   "distance_m": est.distances}))
            s = metrics.rsse_by_assignment(truth.angles, est.angles, truth.distances, est.distances,
                                           eta=P.metrics.eta)
            g = metrics.gospa(truth.angles, est.angles, truth.distances, est.distances,
                              c=P.metrics.gospa_c_deg, p=P.metrics.gospa_p, eta=P.metrics.eta)
            rows["scores"].append(pd.DataFrame({"case": [case], "offset_db": offset, "method": method,
                                                "rsse_angle_deg": s.angle_deg, "rsse_distance_m": s.distance_m,
                                                "gospa": g.total}))
        # integrated target SNR under these beams: |beta|^2 ||a_t^H X||^2 over sigma^2 (per target)
        ang, beta, _ = scene.target_scatterers()
        illum = np.sum(np.abs(steering(ang, sy.n_tx).conj() @ X) ** 2, axis=1)
        rows["truth"].append(pd.DataFrame({
            "case": case, "offset_db": offset, "target": np.arange(Q), "type": scene.types,
            "theta_deg": np.degrees(truth.angles), "distance_m": truth.distances,
            "snr_db": 10 * np.log10(np.abs(beta) ** 2 * illum / P.noise_power_w)}))
        rows["beams"].append(pd.DataFrame({"case": case, "offset_db": offset, "beam": beams,
                                           "theta_deg": np.degrees(codebook_angles(sy.codebook_size)[beams])}))
        parts = {"targets": blk.target_echo,
                 "clutter": scene.echo(X, rng=None, targets=False, noise=False)}
        dbm = {k: 10 * np.log10(np.mean(np.abs(v) ** 2)) + 30 for k, v in parts.items()}
        dbm["noise"] = sy.noise_power_dbm
        rows["power"].append(pd.DataFrame({"case": case, "offset_db": offset, "component": list(dbm),
                                           "dbm": list(dbm.values())}))
    return {k: pd.concat(v, ignore_index=True) for k, v in rows.items()}


# Driving a tracker over simulated blocks with fixed beams (notebooks 02-03) ----------------------
def observations(sim: dict, params, *, n_train: int):
    """Yield (Observation of block l, true state of block l+1) for l = 0..L-2 of a simulation
    ``sim`` from ``rfstudy.sim.scene.simulate_fixed_beams`` (fixed beams at equal power P_Tx / M_s)."""
    echoes = np.asarray(sim["echoes"])
    n_blocks = echoes.shape[0]
    beams = np.asarray(sim["beams"])
    beams = np.broadcast_to(beams, (n_blocks,) + beams.shape[-1:])
    m = beams.shape[-1]
    powers = np.asarray(sim["powers"]) if "powers" in sim else np.full(m, params.tx_power_w / m)
    for l in range(n_blocks - 1):
        training = l < n_train
        truth = TargetState(np.asarray(sim["angles"][l]), np.asarray(sim["distances"][l]))
        obs = Observation(block=l, echo=echoes[l], transmit=np.asarray(sim["transmit"][l]), beams=beams[l],
                          powers=powers, training=training, truth=truth if training else None)
        yield obs, TargetState(np.asarray(sim["angles"][l + 1]), np.asarray(sim["distances"][l + 1]))


def drive(tracker, sim: dict, params, *, n_train: int, predict_training: bool = True) -> dict:
    """Run ``tracker`` over the blocks of ``sim`` with the driver loop (:func:`rfstudy.study.loop.run_blocks`:
    observe -> predict -> learn in training blocks), with the simulation's fixed beams.

    Returns ``{"table": DataFrame (one row per block: block, phase, diagnostics, point-estimate
    errors), "conditioners": (L-1, d_c) normalised c_l, "predictions": {block: Prediction}}``.
    """
    rows, conds, preds = [], [], {}
    blocks = observations(sim, params, n_train=n_train)
    for obs, nxt, st in loop.run_blocks(tracker, blocks, predict_training=predict_training):
        conds.append(tracker.conditioner().cpu().numpy())      # c_l: fixed by observe()
        row = {"block": obs.block, "phase": "training" if obs.training else "inference"}
        if st.prediction is not None:
            preds[obs.block] = st.prediction
            row.update(_scores(st.prediction, nxt))
        row.update(tracker.diagnostics())
        rows.append(row)
    return {"table": pd.DataFrame(rows), "conditioners": np.asarray(conds), "predictions": preds}


def _scores(pred: Prediction, truth: TargetState) -> dict[str, float]:
    """RSSE by index of the point estimate (rfstudy.estimators.metrics) and the sample spread (per-target
    standard deviation, root-summed over targets) of a K-sample prediction."""
    point = pred.point()
    r = metrics.rsse_by_index(truth.angles, point.angles, truth.distances, point.distances)
    spread_a = np.degrees(np.sqrt(np.sum(np.var(pred.angles, axis=0))))
    spread_d = np.sqrt(np.sum(np.var(pred.distances, axis=0)))
    return {"rsse_angle_deg": float(r.angle_deg[0]), "rsse_distance_m": float(r.distance_m[0]),
            "spread_angle_deg": float(spread_a), "spread_distance_m": float(spread_d)}


def guidance_sweep(tracker, conditioners, truths, *, weights, n_samples) -> pd.DataFrame:
    """Score K guided samples for every normalised conditioner c_l against the true x_{l+1}, for
    every guidance weight w in ``weights`` and K in ``n_samples`` (held-out blocks of notebook 03).

    ``truths`` is a sequence of TargetState. Adds the rows of the reference predictor that ignores
    the echo (``w = nan``): the Norm_x mean state, i.e. the running mean of the training states.
    Returns one row per (w, K, block) with the columns of the scores.
    """
    rows = []
    for w in weights:
        for k in n_samples:
            for i, (c, truth) in enumerate(zip(conditioners, truths)):
                pred = tracker.sample(torch.as_tensor(c, dtype=torch.float32, device=tracker.device),
                                      n_samples=int(k), guidance_weight=float(w))
                rows.append({"w": float(w), "K": int(k), "block": i, **_scores(pred, truth)})
    mean = tracker._to_prediction(torch.zeros((1, tracker.state_dim)))      # Norm_x^{-1}(0) = mu_x
    for i, truth in enumerate(truths):
        rows.append({"w": float("nan"), "K": 1, "block": i, "reference": "training mean state",
                     **_scores(mean, truth)})
    return pd.DataFrame(rows)


def sampler_sweep(tracker, conditioners, truths, *, sample_steps, n_samples=None) -> pd.DataFrame:
    """The few-step DDIM sampler (``ddpm.sampler: ddim``, beyond the paper) against the full
    sampler of the paper (T_d steps) on the same trained denoiser, per held-out conditioner c_l:

    for every c_l the full sampler and DDIM with each S in ``sample_steps`` start from the same
    generator state (so from the same x_T); each is scored against the true x_{l+1}
    (rsse_*, spread_* as in :func:`guidance_sweep`) and against the full sampler's samples: the
    error of the sample mean (``mean_err_angle_deg``: root-summed over targets of the difference
    of the per-target mean angles, ``mean_err_distance_m`` likewise) and the ratio of the spreads.
    ``seconds`` is the wall time of the sampling call (the cost). The tracker's sample generator
    ends where the last full-sampler call left it. Returns one row per (sampler, S, block).
    """
    import time

    rows = []
    gen = tracker.sample_generator
    for i, (c, truth) in enumerate(zip(conditioners, truths)):
        ct = torch.as_tensor(c, dtype=torch.float32, device=tracker.device)
        state = gen.get_state()
        t0 = time.perf_counter()
        full = tracker.sample(ct, n_samples=n_samples, sampler="ddpm")
        t_full = time.perf_counter() - t0
        after = gen.get_state()
        ref = {"mean_a": np.mean(full.angles, axis=0), "mean_d": np.mean(full.distances, axis=0),
               **_scores(full, truth)}
        rows.append({"sampler": "ddpm", "S": int(tracker.schedule.n_steps), "block": i, "seconds": t_full,
                     "mean_err_angle_deg": 0.0, "mean_err_distance_m": 0.0, "spread_ratio_angle": 1.0,
                     "spread_ratio_distance": 1.0, **_scores(full, truth)})
        for s in sample_steps:
            gen.set_state(state)
            t0 = time.perf_counter()
            pred = tracker.sample(ct, n_samples=n_samples, sampler="ddim", sample_steps=int(s))
            sec = time.perf_counter() - t0
            sc = _scores(pred, truth)
            da = np.degrees(np.sqrt(np.sum((np.mean(pred.angles, axis=0) - ref["mean_a"]) ** 2)))
            dd = np.sqrt(np.sum((np.mean(pred.distances, axis=0) - ref["mean_d"]) ** 2))
            rows.append({"sampler": "ddim", "S": int(s), "block": i, "seconds": sec,
                         "mean_err_angle_deg": float(da), "mean_err_distance_m": float(dd),
                         "spread_ratio_angle": sc["spread_angle_deg"] / max(ref["spread_angle_deg"], 1e-12),
                         "spread_ratio_distance": sc["spread_distance_m"] / max(ref["spread_distance_m"], 1e-12),
                         **sc})
        gen.set_state(after)
    return pd.DataFrame(rows)


def prediction_table(predictions: dict) -> pd.DataFrame:
    """Tidy samples of ``{block: Prediction}``: block, sample, target, angle_deg, distance_m."""
    frames = []
    for block, pred in predictions.items():
        k, q = pred.angles.shape
        frames.append(pd.DataFrame({"block": block, "sample": np.repeat(np.arange(k), q),
                                    "target": np.tile(np.arange(q), k), "angle_deg": np.degrees(pred.angles).ravel(),
                                    "distance_m": pred.distances.ravel()}))
    return pd.concat(frames, ignore_index=True)


def truth_table(sim: dict, blocks, *, shift: int = 1) -> pd.DataFrame:
    """The true state of block l + ``shift`` for every l in ``blocks`` (what the prediction made
    in block l is scored against): block, target, angle_deg, distance_m."""
    blocks = np.asarray(list(blocks))
    a, d = np.asarray(sim["angles"])[blocks + shift], np.asarray(sim["distances"])[blocks + shift]
    q = a.shape[1]
    return pd.DataFrame({"block": np.repeat(blocks, q), "target": np.tile(np.arange(q), len(blocks)),
                         "angle_deg": np.degrees(a).ravel(), "distance_m": d.ravel()})

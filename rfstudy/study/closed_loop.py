"""The closed loop of Algorithm 1 for any tracker (the study over (method, Q, seed) is rfstudy.study.runner).

One :class:`ClosedLoop` drives one tracker (DDPM, CNN, KF, MUSIC, ESPRIT, or any
:class:`~rfstudy.trackers.base.Tracker` registered in :data:`rfstudy.trackers.METHODS`) through
the blocks of Algorithm 1. Per block l:

1. simulate the block and advance the scene to block l+1 (:class:`rfstudy.sim.scene.BlockWalk`,
   the study's one walk over blocks): X_l from the current beams and powers (Algorithm 1 line 5;
   symbols from the stream ``[seed, 1, l]``) and the echo R_l (eq:vector-echo-mono-dopp; noise from
   ``[seed, 2, l]``); the scene's evolution never depends on the beams,
2. (the truth of block l+1 is the walk's second output),
3. the driver loop (:func:`rfstudy.study.loop.step`): ``tracker.observe`` (R_l; the true state of block
   l only in training blocks l < L_train), ``tracker.predict`` the state of block l+1 (K samples)
   and, in training blocks, ``tracker.learn(truth_{l+1})``,
4. select the beams of block l+1 (eq:beam-score averaged over the K samples, top-M_s, equal power
   P_Tx/M_s; Algorithm 1 lines 15-16) under ``params.beams.policy``,
5. score the prediction against truth_{l+1} (rfstudy.estimators.metrics) and append the result row.

Common random numbers (:mod:`rfstudy.core.seeds`): the scene's evolution draws only from its own
generators built from the seed, and the symbols and noise come from per-block streams keyed by
(seed, l); so every method sees the same trajectories, reflectivities, clutter and noise draws,
and two methods' echoes differ only through their beams.

What a run computes depends on this module's imports and its tracker's, and on nothing above
(no store, no executor): a run's key fingerprints exactly these modules
(:func:`rfstudy.study.keys.run_code_version`). Result rows are tidy (one per block): see :data:`COLUMNS`. Columns starting with ``time_`` are
wall-clock measurements, the only columns that are not bit-reproducible.
"""
from __future__ import annotations

import importlib
from typing import Any, Iterable

import numpy as np
import pandas as pd

from rfstudy.study import loop

from rfstudy.core import seeds
from rfstudy.sim.array import illumination, nearest_beam
from rfstudy.estimators.beams import POLICIES, BeamSelector
from rfstudy.estimators.metrics import SCORE_COLUMNS
from rfstudy.sim.scene import BlockWalk, initial_beams
from rfstudy.trackers import make_tracker
from rfstudy.core.types import TargetState

#: methods whose tracker needs the study layer before its first block (pre-training on simulated
#: scenes, priors): method -> "module:function(tracker)". A run's cache key holds that module's
#: code as well as its tracker's (rfstudy.study.keys.run_modules).
PREPARE: dict[str, str] = {
    "ddpm_plus": "rfstudy.study.pretraining:prepare",
    "cnn_plus": "rfstudy.study.pretraining:prepare",
}


def build_tracker(method: str, params, n_targets: int, *, seed: int):
    """The tracker of one run: :func:`rfstudy.trackers.make_tracker`, then its :data:`PREPARE` step."""
    tracker = make_tracker(method, params, n_targets, seed=seed)
    if method in PREPARE:
        module, function = PREPARE[method].split(":")
        getattr(importlib.import_module(module), function)(tracker)
    return tracker


# Documented columns of a result row (tracker diagnostics follow as ``diag_<name>``).
COLUMNS: dict[str, str] = {
    "seed": "scene seed",
    "Q": "number of targets",
    "method": "tracker name (rfstudy.trackers.METHODS)",
    "policy": "beam policy (params.beams.policy)",
    "block": "l, 0-based; the row scores the prediction of block l+1 made at the end of block l",
    "phase": "training (l < L_train) | inference",
    "rsse_angle_deg": "RSSE of angles [deg] under the method's own scoring (by index if it keeps identities, else by assignment)",
    "rsse_distance_m": "RSSE of distances [m], same scoring",
    "rsse_angle_deg_index": "RSSE of angles, target q against output q",
    "rsse_distance_m_index": "RSSE of distances, by index",
    "rsse_angle_deg_assign": "RSSE of angles under the optimal assignment on angle alone (decision 10)",
    "rsse_distance_m_assign": "RSSE of distances under the optimal assignment on distance alone",
    "rsse_angle_deg_assign_joint": "RSSE of angles under one assignment on angle and distance (eq:per-target-loss-split, metrics.eta)",
    "rsse_distance_m_assign_joint": "RSSE of distances under that joint assignment",
    "gospa": "GOSPA total (metrics.gospa_c_deg, metrics.gospa_p, alpha = 2)",
    "gospa_loc": "GOSPA localisation part", "gospa_missed": "GOSPA missed part", "gospa_false": "GOSPA false part",
    "beams": "codebook indices probed in block l (comma-separated, best score first)",
    "next_beams": "codebook indices chosen for block l+1",
    "beam_hit_rate": "fraction of the Q targets of block l whose nearest codebook beam was probed in block l",
    "illumination_db": "mean over targets of sum_m (P_m/P_Tx)|a_t(theta_q)^H v_m|^2 in block l, dB",
    "echo_dbm": "mean received power of R_l per rx antenna per slot [dBm]",
    "target_echo_dbm": "same for the target part of R_l alone (no clutter, no noise) [dBm]",
    "true_angles_deg": "true angles of block l+1 [deg], comma-separated (exact repr)",
    "true_distances_m": "true distances of block l+1 [m]",
    "est_angles_deg": "predicted point estimate of block l+1 [deg] (Prediction.point())",
    "est_distances_m": "predicted distances of block l+1 [m]",
    "time_observe_s": "wall time of tracker.observe [s]",
    "time_predict_s": "wall time of tracker.predict [s]",
    "time_learn_s": "wall time of tracker.learn [s] (0 in inference)",
    "time_s": "wall time the method spent in this block (observe + predict + learn) [s]",
}

#: scores a method whose point is not the sample mean (``ddpm_plus.point: median``) adds, as
#: ``<score>_sample_mean``: the same block's score of its K samples' mean. Where the point does not
#: feed back (the beams read the samples, ``beams.score_over: samples``; the rows of
#: ``plus.base_tracker: cv`` never hold a prediction) it is the closed-loop score of ``point: mean``.
SAMPLE_MEAN_SCORES = ("rsse_angle_deg_assign", "rsse_distance_m_assign", "rsse_angle_deg_index", "gospa")

TABLE_NAME = "closed_loop"


def _fmt(values) -> str:
    """A 1-D array as an exact, comma-separated string (``repr`` of each float)."""
    return ",".join(repr(float(v)) for v in np.ravel(values))


def parse_list(column: Iterable[str], *, dtype=float) -> np.ndarray:
    """Inverse of the comma-separated list columns: an iterable of B strings -> ``(B, n)`` array."""
    return np.array([[dtype(v) for v in s.split(",")] if s else [] for s in column], dtype=dtype)


def _dbm(power_w: float) -> float:
    return float(10.0 * np.log10(max(power_w, 1e-300)) + 30.0)


class ClosedLoop:
    """One closed loop of Algorithm 1: one tracker, one scene, L blocks.

    Parameters
    ----------
    params : rfstudy.core.params.Params.
    method : a name of :data:`rfstudy.trackers.METHODS`.
    n_targets : Q.
    seed : the scene seed; the tracker is built with the same seed, and the symbols and noise of
        block l come from the streams ``[seed, 1, l]`` and ``[seed, 2, l]`` (:mod:`rfstudy.core.seeds`).

    Attributes
    ----------
    block : the next block to run, 0..L.
    done : True once all L blocks have run.
    rows : the result rows so far (dicts of Python scalars and strings).
    """

    def __init__(self, params, method: str, n_targets: int, seed: int):
        self.params = params
        self.method = str(method)
        self.n_targets = int(n_targets)
        self.seed = int(seed)
        self.policy = str(params.beams.policy)
        if self.policy not in POLICIES:
            raise ValueError(f"unknown beam policy {self.policy!r}; known: {POLICIES}")
        s = params.system
        self.n_blocks, self.n_train = int(s.n_blocks), int(s.n_train_blocks)
        self.selector = BeamSelector(params)
        self.initial = np.asarray(initial_beams(params), dtype=int)
        self.walk = BlockWalk(params, self.n_targets, seed=self.seed, beams=self.initial)   # v_{m,l}, P_{m,l}
        self.tracker = build_tracker(self.method, params, self.n_targets, seed=self.seed)
        self.block = 0
        self.rows: list[dict[str, Any]] = []
        # the last block's prediction and beam scores (for notebook 04; transient, not in state_dict)
        self.last_prediction = None
        self.last_scores = None

    # -- Algorithm 1 ------------------------------------------------------------------------------
    @property
    def scene(self):
        """The scene (at block ``self.block``)."""
        return self.walk.scene

    @property
    def beams(self) -> np.ndarray:
        """The codebook beams of block ``self.block``."""
        return self.walk.beams

    @property
    def powers(self) -> np.ndarray:
        """Their powers [W]."""
        return self.walk.powers

    @property
    def done(self) -> bool:
        return self.block >= self.n_blocks

    def step(self) -> dict[str, Any]:
        """Run block l = ``self.block`` of Algorithm 1; append and return its result row."""
        if self.done:
            raise RuntimeError(f"all {self.n_blocks} blocks have run")
        l = self.block
        training = l < self.n_train
        # 1-2. X_l from v_{m,l}, P_{m,l} and the echo R_l (clutter and noise draws shared by every
        # method), then the scene at block l+1 (never depends on the beams)
        blk, nxt = self.walk.next(target_echo=True)
        illum = self._illumination(blk.truth, blk.vectors, blk.beams, blk.powers)
        # 3. observe, predict block l+1, learn from truth_{l+1} in training blocks (Algorithm 1 lines 6-27)
        st = loop.step(self.tracker, blk.observation(training, with_truth=self.tracker.uses_truth), nxt)
        pred = st.prediction
        # 4. beams of block l+1 (Algorithm 1 lines 15-16)
        next_beams = self._next_beams(pred, nxt, l)
        self.last_prediction = pred
        # 5. score the prediction of block l+1
        row = {"seed": self.seed, "Q": self.n_targets, "method": self.method, "policy": self.policy,
               "block": l, "phase": "training" if training else "inference"}
        point = pred.point()
        row.update(self._score(nxt, point))
        if pred.rule != "mean":              # what the K samples' mean would have scored (same samples)
            sc = self._score(nxt, pred.sample_mean())
            row.update({f"{k}_sample_mean": sc[k] for k in SAMPLE_MEAN_SCORES})
        row.update({
            "beams": ",".join(str(int(b)) for b in blk.beams),
            "next_beams": ",".join(str(int(b)) for b in next_beams),
            "beam_hit_rate": illum["hit"], "illumination_db": illum["db"],
            "echo_dbm": _dbm(float(np.mean(np.abs(blk.echo) ** 2))),
            "target_echo_dbm": _dbm(float(np.mean(np.abs(blk.target_echo) ** 2))),
            "true_angles_deg": _fmt(np.degrees(nxt.angles)), "true_distances_m": _fmt(nxt.distances),
            "est_angles_deg": _fmt(np.degrees(point.angles)), "est_distances_m": _fmt(point.distances),
            "time_observe_s": st.time_observe_s, "time_predict_s": st.time_predict_s,
            "time_learn_s": st.time_learn_s, "time_s": st.time_s,
        })
        for k, v in self.tracker.diagnostics().items():
            row[f"diag_{k}"] = float(v)
        self.rows.append(row)
        self.walk.steer(next_beams)
        self.block += 1
        return row

    def run(self, n_blocks: int | None = None) -> pd.DataFrame:
        """Step ``n_blocks`` more blocks (default: to the end) and return :meth:`table`."""
        stop = self.n_blocks if n_blocks is None else min(self.n_blocks, self.block + int(n_blocks))
        while self.block < stop:
            self.step()
        return self.table()

    def table(self) -> pd.DataFrame:
        """The result rows so far as a tidy DataFrame (one row per block)."""
        df = pd.DataFrame(self.rows)
        if len(df):
            df["phase"] = pd.Categorical(df["phase"], categories=["training", "inference"])
        return df

    # -- pieces ------------------------------------------------------------------------------------
    def _next_beams(self, pred, nxt: TargetState, l: int) -> np.ndarray:
        # random: a stateless per-block generator, so nothing to checkpoint
        rng = seeds.random_beams_generator(self.seed, l) if self.policy == "random" else None
        beams, self.last_scores = self.selector.next_beams(self.policy, pred, nxt, fixed=self.initial, rng=rng)
        return beams

    def _illumination(self, truth: TargetState, V: np.ndarray, beams, powers) -> dict[str, float]:
        """Beam hit rate (the target's best codebook beam was probed) and the mean normalised
        illumination sum_m (P_m/P_Tx)|a_t(theta_q)^H v_m|^2 of the true targets of block l."""
        illum = illumination(truth.angles, V, powers, self.params.tx_power_w)     # (Q,)
        best = nearest_beam(truth.angles, self.selector.codebook.shape[0])        # (Q,)
        hit = np.isin(best, beams).mean()
        return {"hit": float(hit), "db": float(10 * np.log10(max(illum.mean(), 1e-300)))}

    def _score(self, truth: TargetState, est: TargetState) -> dict[str, float]:
        """RSSE by index and by assignment, and GOSPA with its parts, of one block
        (:func:`rfstudy.estimators.metrics.score`); ``rsse_*`` follow the method's own scoring rule
        (docs/decisions.md, scoring: by index if it keeps identities, else by assignment)."""
        from rfstudy.estimators import metrics

        sc = metrics.score(truth.angles, est.angles, truth.distances, est.distances, self.params)
        out = {k: float(np.asarray(sc[k]).ravel()[0]) for k in SCORE_COLUMNS}
        suffix = "index" if self.tracker.keeps_identity else "assign"
        return {"rsse_angle_deg": out[f"rsse_angle_deg_{suffix}"],
                "rsse_distance_m": out[f"rsse_distance_m_{suffix}"], **out}

    # -- state ---------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything mutable: tracker, scene, beams, powers, block and rows (tensors and Python
        scalars only, so ``torch.load(..., weights_only=True)`` reads it)."""
        return {
            "method": self.method, "n_targets": self.n_targets, "seed": self.seed, "policy": self.policy,
            "block": self.block, **self.walk.state_dict(),
            "rows": [dict(r) for r in self.rows],
            "tracker": self.tracker.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the loop then continues bit for bit."""
        for key in ("method", "n_targets", "seed", "policy"):
            if state[key] != getattr(self, key):
                raise ValueError(f"state of {key}={state[key]!r} does not fit this loop ({getattr(self, key)!r})")
        self.block = int(state["block"])
        self.walk.load_state_dict(state)
        self.rows = [dict(r) for r in state["rows"]]
        self.tracker.load_state_dict(state["tracker"])

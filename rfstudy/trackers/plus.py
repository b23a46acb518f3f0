r"""Beyond the paper: ``ddpm_plus`` and ``cnn_plus``, learned trackers whose conditioner the echo
can identify (arXiv 2510.25464 reproduced in notebooks 01-05; this module is notebook 07's).

The paper's C-DDPM conditions on c_l = Norm_c([z_l, E_l]) (a VAE code of the raw echo) and
predicts the 3Q-vector of the next state ordered by target index. Notebook 05 shows it never
reads that conditioner. The trackers here change five things, each a named parameter of the
``ddpm_plus:`` / ``cnn_plus:`` sections (params/paper.yaml):

1. **A stable conditioner** built from deterministic functions of the echo (nothing learned, so a
   replay buffer never holds stale codes): the block's subspace estimate (``subspace``: ESPRIT or
   MUSIC angles with LS distances, :func:`rfstudy.estimators.doa.estimate_targets`) and the transmit
   illumination :math:`\sum_m (P_m/P_{Tx})|\mathbf a_t(\theta)^H\mathbf v_m|^2` of the direction
   concerned (which beams were lit). Norm_c and Norm_x are computed on the pre-training set (or
   on the online training blocks when there is none) and frozen afterwards.
2. **Per-target rows** (a state the echo can identify). One shared model acts on one target at a
   time: state :math:`\mathbf x_{l+1,q} = [\sin\theta, \cos\theta, \rho(d)]` (eq:state_pack_sincos
   for one target), conditioner the features of that target only, so every block gives Q
   training rows and no row depends on an arbitrary target order. By default
   (``recurrent: false``) the rows are the Q subspace estimates of the block sorted by angle, with
   their rank (q + 1/2)/Q; the label of row q is the true target assigned to estimate q (optimal
   assignment on angle, on one axis the q-th target in angle order): a set estimator, scored by
   assignment. The rank lets the model fall back on the order statistics of the targets (the
   echo-free ``grid`` guess) where the estimates carry nothing.
3. **Recurrent tracks** (``recurrent: true``, the alternative): the tracker keeps its own estimate
   of every track, the features are the track's estimate of block l (sin theta, rho), its last
   change (a velocity), the associated subspace estimate relative to it (Hungarian assignment on
   angle inside ``gate_deg``, else a zero offset and a 0 flag) and the illumination of the
   track's direction; so a target the beams miss in a block is carried by the learned motion
   prior. Tracks start from the truth of block 0 (a training block) in target-index order and
   carry that identity; the association uses angles only, so tracks swap where targets cross, and
   the method is scored by assignment (``keeps_identity = False``); the table also holds the
   by-index RSSE (how much identity survives) and GOSPA. ``pretrain_rollouts`` adds DAgger-style
   rounds (:func:`rollout_rows`): the pre-trained tracker runs its own closed loop on new scenes
   and learns from the priors it produces itself.
4. **Residual prediction** (``residual: true``): the model predicts x_{l+1,q} minus the packed
   state of its base (the track's estimate, or the subspace estimate without recurrence).
5. **The echo is validated before it is trusted** (``validate_echo: true``). In the training
   blocks the truth is known, so at the first inference block the tracker decides once
   (:meth:`PlusTracker._decide`): two echo-free predictions are fitted on the first half of the
   training blocks, the *rank prior's* angles (:func:`rank_prior`: the mean q-th target in angle
   order over ``prior_scenes`` simulated trajectories with seeds disjoint from the evaluation
   seeds) at the scene's mean distance, and the scene's own mean q-th target in angle order
   (better where the targets barely move during the run); the better on the second half is the
   fallback. If the block's subspace estimates were not closer to the truth than the fallback on
   that second half (angle RSSE by assignment, :func:`validation_rsse_deg`), the echo carries no
   usable target information in this run (the paper's link budget, where ESPRIT and MUSIC return
   the clutter lit by the beams) and every inference prediction is the fallback, so the tracker
   does not invent targets it cannot see. The decision, the fallback chosen and both RSSEs are in
   the table (``diag_echo_used``, ``diag_fallback_scene``, ``diag_validation_rsse_subspace_deg``,
   ``diag_validation_rsse_fallback_deg``).

**Training.** In training blocks the recurrent input is the truth of blocks l and l-1 plus a
perturbation of random size (``prior_noise_deg``: log-uniform per row between the two values, in
angle; ``prior_noise_m`` per degree in distance; the errors of blocks l-1 and l correlated by
``prior_correlation``), so the
model sees priors as good and as bad as its own and learns how far to trust each input. In
inference the input is the tracker's own estimate (the K-sample mean). Optional **offline
pre-training** (``pretrain_scenes`` > 0): blocks simulated from scenes of seeds
``pretrain_seed + i`` (disjoint from every evaluation seed: the profile validation says so),
beams chosen by ``beams.policy`` on the noisy truth (``predicted``/``oracle``), at random
(``random``) or fixed, then ``pretrain_epochs`` epochs over the rows; then the paper's online
phase (``epochs_per_block`` epochs over the replay buffer in each training block). The
pre-trained weights depend only on the parameters and Q, not on the evaluation seed, and are
cached per process (:func:`pretrained`), so every seed starts from the same model.

``ddpm_plus`` samples K = ``n_samples`` draws per target with classifier-free guidance
(eq:ddpm_score, weight ``guidance_weight``, conditioner dropped with ``p_drop`` in training)
inside the reverse step of eq:reverese_DDPM, on the library's :class:`~rfstudy.models.ddpm.Denoiser`;
``cnn_plus`` regresses the same rows with the library's :class:`~rfstudy.models.cnn.CNNRegressor`
(K = 1), so a gain of one over the other is the model's, not the features'.
"""
from __future__ import annotations

import json
import time
from typing import Any, ClassVar

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from rfstudy.estimators import doa
from rfstudy.sim.array import steering
from rfstudy.estimators.beams import BeamSelector
from rfstudy.sim.echo import equal_powers
from rfstudy.estimators.features import distance_to_rho, rho_to_distance, state_bounds
from rfstudy.models import ReplayBuffer, generator, init_parameters_, resolve_device, train_epochs
from rfstudy.models.cnn import CNNRegressor, cnn_loss
from rfstudy.models.ddpm import Denoiser, Schedule, ddpm_loss
from rfstudy.models.sampling import DDPMScheduler, guided_sample
from rfstudy.trackers.base import Tracker
from rfstudy.trackers.learned import learned_state, load_learned_state
from rfstudy.core.types import Observation, Prediction, TargetState

SUBSPACES = ("esprit", "music")
#: beams of the pre-training rows (``pretrain_beams``): ``policy`` = ``beams.policy`` on the noisy
#: truth; or one policy of rfstudy.estimators.beams for those rows only (``random``: beams that say nothing
#: about where the targets are)
PRETRAIN_BEAMS = ("policy", "predicted", "oracle", "random", "fixed")
#: feature names of one row, recurrent and not (the conditioner's coordinates, in order)
FEATURES_RECURRENT = ("u", "rho", "du_velocity", "drho_velocity", "du_measured", "drho_measured",
                      "associated", "illumination")
FEATURES_SNAPSHOT = ("u", "rho", "illumination", "rank")


# Features -----------------------------------------------------------------------------------------
def pack_rows(angles, rho) -> np.ndarray:
    """Per-target packed state [sin theta, cos theta, rho]: ``(..., Q)`` -> ``(..., Q, 3)``."""
    angles = np.asarray(angles, dtype=np.float64)
    return np.stack([np.sin(angles), np.cos(angles), np.asarray(rho, dtype=np.float64)], axis=-1)


def unpack_rows(x) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`pack_rows`: angles by atan2 and rho, ``(..., 3)`` -> two ``(...)``."""
    x = np.asarray(x, dtype=np.float64)
    return np.arctan2(x[..., 0], x[..., 1]), x[..., 2]


def illumination(angles, V, powers, tx_power_w: float) -> np.ndarray:
    r"""Normalised transmit illumination :math:`\sum_m (P_m/P_{Tx})|\mathbf a_t(\theta)^H\mathbf v_m|^2`
    of every angle ``(...)`` under beam vectors ``V`` ``(M_s, N_t)``: ``(...)`` (1 on a lit beam's
    peak at full power, about 0 off every beam)."""
    a_h = steering(angles, V.shape[1]).conj()
    return (np.abs(a_h @ V.T) ** 2) @ (np.asarray(powers, dtype=float) / tx_power_w)


def associate(track_angles, meas_angles, gate_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Optimal one-to-one assignment of measurements to tracks on |delta theta| (Hungarian).

    Returns ``index`` (Q_tracks,) of the measurement given to each track and ``ok`` (Q_tracks,)
    True where that pair is closer than ``gate_rad``."""
    cost = np.abs(np.asarray(track_angles)[:, None] - np.asarray(meas_angles)[None, :])
    rows, cols = linear_sum_assignment(cost)
    index = np.zeros(len(track_angles), dtype=int)
    index[rows] = cols
    ok = cost[np.arange(len(track_angles)), index] < gate_rad
    return index, ok


def recurrent_features(est_angles, est_rho, prev_angles, prev_rho, meas_angles, meas_rho, illum,
                       gate_rad: float) -> np.ndarray:
    """Rows of :data:`FEATURES_RECURRENT` for the Q tracks ``(Q, 8)``: see the module docstring."""
    idx, ok = associate(est_angles, meas_angles, gate_rad)
    u, up = np.sin(est_angles), np.sin(prev_angles)
    du_m = np.where(ok, np.sin(meas_angles[idx]) - u, 0.0)
    drho_m = np.where(ok, meas_rho[idx] - est_rho, 0.0)
    return np.stack([u, est_rho, u - up, est_rho - prev_rho, du_m, drho_m, ok.astype(float), illum], axis=-1)


def snapshot_features(meas_angles, meas_rho, illum) -> np.ndarray:
    """Rows of :data:`FEATURES_SNAPSHOT` for the Q sorted subspace estimates ``(Q, 4)``.

    ``rank`` = (q + 1/2) / Q, the row's place in the angle order. The label of sorted estimate q
    is the true target assigned to it, which on one angle axis is the q-th target in angle order
    (the sorted matching is optimal for |delta theta|). Where the estimate carries nothing (the
    paper's link budget) the best a row can do is the mean q-th order statistic of the targets'
    angles, which the rank lets the model learn, the echo-free ``grid`` reference of
    :mod:`rfstudy.study.diagnostics`; where the estimate is good the model follows it."""
    q = np.shape(meas_angles)[-1]
    rank = (np.arange(q) + 0.5) / q
    return np.stack([np.sin(meas_angles), meas_rho, illum, rank], axis=-1)


def _perturb(rng: np.random.Generator, angles, rho, lo_deg: float, hi_deg: float, m_per_deg: float,
             d_range: float, n: int = 2, corr: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` correlated perturbations of (angles, rho) of one block: per-target size log-uniform in
    [lo_deg, hi_deg] (angle) and ``m_per_deg`` metres per degree (distance, in rho units)."""
    q = np.shape(angles)[-1]
    if hi_deg <= 0:
        return [(np.asarray(angles, float).copy(), np.asarray(rho, float).copy()) for _ in range(n)]
    size = np.exp(rng.uniform(np.log(max(lo_deg, 1e-6)), np.log(hi_deg), q))          # (Q,) deg
    out, ea, ed = [], rng.standard_normal(q), rng.standard_normal(q)
    c = float(corr)
    for _ in range(n):
        out.append((angles + np.radians(size) * ea, rho + size * m_per_deg / d_range * ed))
        ea = c * ea + np.sqrt(1 - c * c) * rng.standard_normal(q)
        ed = c * ed + np.sqrt(1 - c * c) * rng.standard_normal(q)
    return out


# Pre-training data ------------------------------------------------------------------------------
def _section_key(params, section: str, n_targets: int) -> str:
    """What the pre-trained model of ``section`` depends on: everything but the run bookkeeping."""
    tree = params.to_dict()
    for k in ("profile", "seeds", "run", "kf", "vae", "ddpm", "cnn", "beams"):
        if k != "beams":
            tree.pop(k, None)
    other = "cnn_plus" if section == "ddpm_plus" else "ddpm_plus"
    tree.pop(other, None)
    tree.get("scene", {}).pop("q_values", None)
    tree.get("scene", {}).pop("n_targets", None)
    return json.dumps({"section": section, "Q": int(n_targets), "p": tree}, sort_keys=True, default=str)


def simulate_rows(params, section: str, n_targets: int, seeds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-target training rows of the scenes ``seeds`` (``section`` names the feature options):
    ``(conditioners (R, d_c), residual targets (R, 3), bases (R, 3))`` in physical units.

    Each scene runs ``system.n_blocks`` blocks (``<section>.pretrain_blocks`` when positive); the
    beams of block l follow ``beams.policy`` on the noisy truth of block l (the loop's beams come
    from the tracker's own prediction of block l)."""
    from rfstudy.sim.scene import Scene, initial_beams, simulate_block

    m = params[section]
    sy = params.system
    bounds = state_bounds(params)
    d_range = np.log(bounds["d_max"] / bounds["d_min"])
    selector = BeamSelector(params)
    n_blocks = int(m.pretrain_blocks) if m.pretrain_blocks > 0 else int(sy.n_blocks)
    conds, targets, bases = [], [], []
    for seed in seeds:
        scene = Scene(params, n_targets, seed=int(seed))
        rng = np.random.default_rng([int(seed), 7])
        beams = np.asarray(initial_beams(params), dtype=int)
        prev = scene.truth()
        for l in range(n_blocks):
            truth = scene.truth()
            rho_t, rho_p = (distance_to_rho(t.distances, **bounds) for t in (truth, prev))
            if l > 0:
                noisy = _perturb(rng, truth.angles, rho_t, *m.prior_noise_deg, m.prior_noise_m, d_range, n=1)[0]
                guess = Prediction(noisy[0], rho_to_distance(noisy[1], **bounds))   # one sample (K = 1)
                policy = params.beams.policy if m.pretrain_beams == "policy" else m.pretrain_beams
                beams, _ = selector.next_beams(policy, guess, guess, fixed=beams, rng=rng)
            powers = equal_powers(params, len(beams))
            blk = simulate_block(scene, beams, powers, seed=int(seed), block=l)   # streams [seed, 1|2, l]
            obs = Observation(block=l, echo=blk.echo, transmit=blk.transmit, beams=beams, powers=powers,
                              training=True, truth=truth)
            scene.advance()
            nxt = scene.truth()
            c, base, _ = training_rows(params, section, obs, prev, rng)
            x = pack_rows(nxt.angles, distance_to_rho(nxt.distances, **bounds))
            if not m.recurrent:                       # label of row q: the truth assigned to estimate q
                x = x[_assign_truth(base, nxt)]
            conds.append(c)
            targets.append(x - base if m.residual else x)
            bases.append(base)
            prev = truth
    return np.concatenate(conds), np.concatenate(targets), np.concatenate(bases)


def _assign_truth(base_rows, nxt: TargetState) -> np.ndarray:
    """Index of the true target of block l+1 assigned (on angle) to each base row."""
    ang, _ = unpack_rows(base_rows)
    cost = np.abs(ang[:, None] - np.asarray(nxt.angles)[None, :])
    rows, cols = linear_sum_assignment(cost)
    out = np.zeros(len(ang), dtype=int)
    out[rows] = cols
    return out


def sorted_label_rows(labels, n_targets: int) -> np.ndarray:
    """Packed label rows ``(R, 3)``, Q per block, as ``(B, Q, 3)`` sorted by angle within each block."""
    x = np.asarray(labels, dtype=np.float64).reshape(-1, int(n_targets), 3)
    order = np.argsort(np.arctan2(x[..., 0], x[..., 1]), axis=1)
    return np.take_along_axis(x, order[..., None], axis=1)


_PRIOR_CACHE: dict[str, np.ndarray] = {}


def rank_prior(params, section: str, n_targets: int) -> np.ndarray:
    """The echo-free rank prior ``(Q, 3)`` (packed rows, :func:`pack_rows`): the mean over every
    block of ``<section>.prior_scenes`` simulated scenes (seeds ``pretrain_seed + i``, disjoint
    from the evaluation seeds; trajectories only, no echo, ``system.n_blocks`` blocks each) of the
    q-th target in angle order (sin, cos and rho(d) averaged). For targets spread uniformly over
    the sector this is the ``grid`` reference of rfstudy.study.diagnostics, with the distances the scene
    model implies; cached per process."""
    from rfstudy.sim.scene import Scene

    m = params[section]
    tree = json.loads(_section_key(params, section, n_targets))
    tree["p"].pop(section)
    tree["section"] = "prior"                    # the same for ddpm_plus and cnn_plus
    key = json.dumps({"prior": [int(m.prior_scenes), int(m.pretrain_seed)], **tree}, sort_keys=True)
    if key not in _PRIOR_CACHE:
        bounds = state_bounds(params)
        total, n = np.zeros((int(n_targets), 3)), 0
        for i in range(int(m.prior_scenes)):
            scene = Scene(params, n_targets, seed=int(m.pretrain_seed) + i)
            for _ in range(int(params.system.n_blocks)):
                t = scene.truth()
                total += sorted_label_rows(pack_rows(t.angles, distance_to_rho(t.distances, **bounds)), n_targets)[0]
                n += 1
                scene.advance()
        _PRIOR_CACHE[key] = total / max(n, 1)
    return _PRIOR_CACHE[key].copy()


def validation_rsse_deg(estimates, truths) -> float:
    """Mean over blocks of the angle RSSE [deg] of sorted ``estimates`` against sorted ``truths``
    ``(B, Q)`` [rad] (on one angle axis the sorted matching is the optimal assignment)."""
    e, t = np.sort(np.asarray(estimates, float), -1), np.sort(np.asarray(truths, float), -1)
    return float(np.degrees(np.sqrt(((e - t) ** 2).sum(-1))).mean())


def measure(params, section: str, obs: Observation, n_targets: int) -> tuple[np.ndarray, np.ndarray]:
    """The block's subspace estimate (sorted angles [rad], rho) of ``<section>.subspace``."""
    est = doa.estimate_targets(obs.echo, obs.transmit, n_targets, params, method=params[section].subspace)
    return np.asarray(est.angles), distance_to_rho(est.distances, **state_bounds(params))


def training_rows(params, section, obs: Observation, prev: TargetState, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Conditioner rows, base rows and the block's sorted subspace angles [rad] of a training
    block whose truth (of l and l-1) is known."""
    m = params[section]
    bounds = state_bounds(params)
    d_range = np.log(bounds["d_max"] / bounds["d_min"])
    q = len(obs.truth.angles)
    meas_a, meas_r = measure(params, section, obs, q)
    V = BeamSelector(params).vectors(obs.beams)
    if not m.recurrent:
        c = snapshot_features(meas_a, meas_r, illumination(meas_a, V, obs.powers, params.tx_power_w))
        return c, pack_rows(meas_a, meas_r), meas_a
    rho_t = distance_to_rho(obs.truth.distances, **bounds)
    rho_p = distance_to_rho(prev.distances, **bounds)
    (pa, pr), (ea, er) = _perturb(rng, np.asarray(prev.angles), rho_p, *m.prior_noise_deg, m.prior_noise_m, d_range,
                                  corr=m.prior_correlation)
    # block l's perturbation correlated with block l-1's: shift it onto block l's truth
    ea, er = ea - prev.angles + obs.truth.angles, er - rho_p + rho_t
    c = recurrent_features(ea, er, pa, pr, meas_a, meas_r, illumination(ea, V, obs.powers, params.tx_power_w),
                           np.radians(m.gate_deg))
    return c, pack_rows(ea, er), meas_a


_FEATURE_KEYS = ("subspace", "recurrent", "residual", "gate_deg", "prior_noise_deg", "prior_noise_m", "prior_correlation",
                 "pretrain_scenes", "pretrain_seed", "pretrain_blocks")   # the rows of simulate_rows depend on these only
_ROWS_CACHE: dict[str, tuple] = {}
_MODEL_CACHE: dict[str, dict] = {}


def pretrain_rows(params, section: str, n_targets: int):
    """Cached :func:`simulate_rows` over the pre-training seeds, with its wall time [s]."""
    m = params[section]
    seeds = [int(m.pretrain_seed) + i for i in range(int(m.pretrain_scenes))]
    # the rows depend on the feature options and the simulation, not on the model: share them
    tree = json.loads(_section_key(params, section, n_targets))
    tree["section"] = "rows"
    feat = tree["p"].pop(section)
    tree["p"]["feat"] = {k: feat[k] for k in _FEATURE_KEYS}
    key = json.dumps(tree, sort_keys=True)
    if key not in _ROWS_CACHE:
        t0 = time.perf_counter()
        rows = simulate_rows(params, section, n_targets, seeds)
        _ROWS_CACHE.clear()                      # keep one set: the rows of a few scenes are large
        _ROWS_CACHE[key] = (rows, time.perf_counter() - t0)
    return _ROWS_CACHE[key]


def rollout_rows(tracker: "PlusTracker", seeds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the tracker's own closed loop (DAgger-style, ``pretrain_rollouts``): ``tracker``
    (holding the weights of the pre-training so far) tracks each scene of ``seeds`` in inference
    mode from the truth of block 0, its beams following ``beams.policy`` on its own prediction;
    row q of block l is its conditioner of that block with the label of the true target of block
    l+1 assigned (on angle) to its base row q. So the model learns from the priors it produces
    itself (errors that grow, tracks that are lost), not only from truth plus random error."""
    from rfstudy.sim.scene import Scene, initial_beams, simulate_block

    params, m = tracker.params, tracker.m
    bounds = state_bounds(params)
    selector = BeamSelector(params)
    n_blocks = int(m.pretrain_blocks) if m.pretrain_blocks > 0 else int(params.system.n_blocks)
    conds, targets, bases = [], [], []
    for seed in seeds:
        scene = Scene(params, tracker.n_targets, seed=int(seed))
        rng = np.random.default_rng([int(seed), 8])
        beams = np.asarray(initial_beams(params), dtype=int)
        tracker.reset_tracks()
        for l in range(n_blocks):
            truth = scene.truth()
            powers = equal_powers(params, len(beams))
            blk = simulate_block(scene, beams, powers, seed=int(seed), block=l)
            first = l == 0                                   # tracks start from the truth of block 0
            tracker.observe(Observation(block=l, echo=blk.echo, transmit=blk.transmit, beams=beams, powers=powers,
                                        training=first, truth=truth if first else None))
            scene.advance()
            nxt = scene.truth()
            if not first:
                base = tracker._base
                x = pack_rows(nxt.angles, distance_to_rho(nxt.distances, **bounds))[_assign_truth(base, nxt)]
                conds.append(tracker._c.copy())
                targets.append(x - base if m.residual else x)
                bases.append(base.copy())
            beams, _ = selector.next_beams(params.beams.policy, tracker.predict(), nxt, fixed=beams, rng=rng)
    tracker.reset_tracks()
    return np.concatenate(conds), np.concatenate(targets), np.concatenate(bases)


# The trackers -----------------------------------------------------------------------------------
class _FrozenNorm:
    """Per-coordinate mean and std of the training rows, fitted once and then frozen (Norm_c, Norm_x)."""

    def __init__(self, dim: int, eps: float):
        self.mean, self.std, self.eps, self.fitted = np.zeros(dim), np.ones(dim), float(eps), False

    def fit(self, rows) -> None:
        rows = np.asarray(rows, dtype=np.float64)
        self.mean, self.std, self.fitted = rows.mean(0), rows.std(0), True

    def __call__(self, x):
        return (np.asarray(x, dtype=np.float64) - self.mean) / (self.std + self.eps)

    def inverse(self, y):
        return np.asarray(y, dtype=np.float64) * (self.std + self.eps) + self.mean

    def state_dict(self):
        return {"mean": torch.from_numpy(self.mean.copy()), "std": torch.from_numpy(self.std.copy()),
                "fitted": self.fitted}

    def load_state_dict(self, s):
        self.mean, self.std = s["mean"].numpy().copy(), s["std"].numpy().copy()
        self.fitted = bool(s["fitted"])


class PlusTracker(Tracker):
    """Shared machinery of :class:`DDPMPlusTracker` and :class:`CNNPlusTracker` (module docstring)."""

    # tracks carry the target order of block 0 through the recursion, but the association is on
    # angle only and tracks swap where targets cross: scored by assignment (the table has both)
    keeps_identity = False
    section: ClassVar[str]

    def __init__(self, params, n_targets: int, *, seed: int, pretrain: bool = True):
        super().__init__(params, n_targets, seed=seed)
        m = params[self.section]
        self.m = m
        self.device = resolve_device(m.device)
        self.bounds = state_bounds(params)
        self.d_range = float(np.log(self.bounds["d_max"] / self.bounds["d_min"]))
        self.cond_dim = len(FEATURES_RECURRENT if m.recurrent else FEATURES_SNAPSHOT)
        self.norm_c = _FrozenNorm(self.cond_dim, params.features.ema_eps)
        self.norm_x = _FrozenNorm(3, params.features.ema_eps)
        self.selector = BeamSelector(params)
        self.buffer = ReplayBuffer(m.buffer_size, [self.cond_dim, 3], device=self.device)
        s_train, s_sample, s_prior = (int(s) for s in np.random.SeedSequence([self.seed, 14]).generate_state(3))
        self.train_generator = generator(s_train, self.device)
        self.sample_generator = generator(s_sample, self.device)
        self.rng = np.random.default_rng(s_prior)
        self._prior_rows: np.ndarray | None = None   # (Q, 3) the echo-free rank prior (rank_prior), once needed
        self.pretrain_s = 0.0
        if pretrain:
            self._load_or_pretrain()
        else:                                  # a bare model (the rollouts of the pre-training)
            self.model = self._fresh_model(0)
        self.optimiser = torch.optim.Adam(self.model.parameters(), lr=m.lr)
        if pretrain and m.pretrain_scenes > 0 and m.rehearsal_rows > 0:
            self._rehearse()
        self.reset_tracks()
        self._training = True
        self._diag: dict[str, float] = {}

    def _rehearse(self) -> None:
        """Rehearsal (``rehearsal_rows``): that many pre-training rows, drawn once from the
        pre-training seed (the same for every evaluation seed), fill the replay buffer before the
        online phase, so the online epochs adapt the model to the scene without forgetting the
        prior of the pre-training scenes; the scene's own rows push them out as they arrive."""
        (c, x, _), _ = pretrain_rows(self.params, self.section, self.n_targets)
        n = min(int(self.m.rehearsal_rows), len(c), self.buffer.capacity)
        pick = np.random.default_rng([int(self.m.pretrain_seed), 17]).choice(len(c), size=n, replace=False)
        for i in np.sort(pick):
            self.buffer.push(c[i], x[i])

    def reset_tracks(self) -> None:
        """Forget every track (a new scene)."""
        # tracks: own estimate of the current block and of the previous one (angles, rho), (Q,) each
        self._est: tuple[np.ndarray, np.ndarray] | None = None
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._prev_truth: TargetState | None = None
        self._missed = np.zeros(self.n_targets, dtype=np.int64)   # blocks in a row without association
        self._n_reacquired = 0
        self._c: np.ndarray | None = None          # (Q, d_c) conditioner rows of the last block
        self._base: np.ndarray | None = None       # (Q, 3) base rows
        # validate_echo: sorted true angles, sorted subspace angles and the true distances in the
        # angle order (3, Q) of every training block; the decision taken on them at the first
        # inference block (None = not taken yet) and the echo-free fallback it chose
        self._val: list[np.ndarray] = []
        self._use_echo: bool | None = None
        self._fallback: tuple[np.ndarray, np.ndarray] | None = None
        self._fallback_kind = ""
        self._val_rsse = (float("nan"), float("nan"))

    # hooks
    def _build_model(self) -> torch.nn.Module:
        raise NotImplementedError

    def _loss(self, x, c):
        raise NotImplementedError

    def _draw(self, c: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """Normalised state draws ``(K, Q, 3)`` for normalised conditioner rows ``c`` ``(Q, d_c)``."""
        raise NotImplementedError

    # pre-training
    def _fresh_model(self, seed: int) -> torch.nn.Module:
        return init_parameters_(self._build_model(), generator(seed)).to(self.device)

    def _load_or_pretrain(self) -> None:
        m = self.m
        if m.pretrain_scenes <= 0:
            s_model = int(np.random.SeedSequence([self.seed, 15]).generate_state(1)[0])
            self.model = self._fresh_model(s_model)
            return
        key = _section_key(self.params, self.section, self.n_targets)
        if key not in _MODEL_CACHE:
            t0 = time.perf_counter()
            (c, x, _), sim_s = pretrain_rows(self.params, self.section, self.n_targets)
            s_model, s_gen = (int(s) for s in np.random.SeedSequence([int(m.pretrain_seed), 16]).generate_state(2))
            model = self._fresh_model(s_model)
            self.norm_c.fit(c)
            self.norm_x.fit(x)
            self.model = model
            opt = torch.optim.Adam(model.parameters(), lr=m.lr)
            ct = torch.as_tensor(self.norm_c(c), dtype=torch.float32, device=self.device)
            xt = torch.as_tensor(self.norm_x(x), dtype=torch.float32, device=self.device)
            gen = generator(s_gen, self.device)
            saved = self.train_generator
            self.train_generator = gen
            model.train()
            losses = train_epochs(self._loss, opt, [xt, ct], epochs=int(m.pretrain_epochs),
                                  batch_size=int(m.batch_size), generator=gen)
            rollout_s = 0.0
            for r in range(int(m.pretrain_rollouts)):   # DAgger-style rounds on the model's own priors
                t_r = time.perf_counter()
                seeds = [int(m.pretrain_seed) + (r + 1) * int(m.pretrain_scenes) + i
                         for i in range(int(m.pretrain_scenes))]          # new scenes each round
                roller = type(self)(self.params, self.n_targets, seed=seeds[0], pretrain=False)
                roller.model, roller.norm_c, roller.norm_x = model, self.norm_c, self.norm_x
                c_r, x_r, _ = rollout_rows(roller, seeds)
                c, x = np.concatenate([c, c_r]), np.concatenate([x, x_r])
                ct = torch.as_tensor(self.norm_c(c), dtype=torch.float32, device=self.device)
                xt = torch.as_tensor(self.norm_x(x), dtype=torch.float32, device=self.device)
                model.train()
                losses = train_epochs(self._loss, opt, [xt, ct], epochs=int(m.pretrain_epochs),
                                      batch_size=int(m.batch_size), generator=gen)
                rollout_s += time.perf_counter() - t_r
            self.train_generator = saved
            _MODEL_CACHE[key] = {"model": {k: v.detach().clone() for k, v in model.state_dict().items()},
                                 "norm_c": self.norm_c.state_dict(), "norm_x": self.norm_x.state_dict(),
                                 "simulate_s": sim_s, "train_s": time.perf_counter() - t0 - rollout_s,
                                 "rollout_s": rollout_s, "rows": int(len(c)),
                                 "loss": float(losses[-1]) if losses else float("nan")}
        cached = _MODEL_CACHE[key]
        self.model = self._fresh_model(0)
        self.model.load_state_dict(cached["model"])
        self.norm_c.load_state_dict(cached["norm_c"])
        self.norm_x.load_state_dict(cached["norm_x"])
        self.pretrain_info = {k: cached[k] for k in ("simulate_s", "train_s", "rollout_s", "rows", "loss")}

    # the loop
    def observe(self, obs: Observation) -> None:
        m, q = self.m, self.n_targets
        self._training = bool(obs.training)
        V = self.selector.vectors(obs.beams)
        if obs.training and obs.truth is not None:
            prev = self._prev_truth if self._prev_truth is not None else obs.truth
            c, base, meas_a = training_rows(self.params, self.section, obs, prev, self.rng)
            if m.validate_echo:   # the block's subspace estimate against its truth (sorted angles)
                order = np.argsort(obs.truth.angles)
                self._val.append(np.stack([np.asarray(obs.truth.angles)[order], np.sort(meas_a),
                                           np.asarray(obs.truth.distances)[order]]))
            self._prev_truth = obs.truth
            if self._est is None:            # tracks start from the truth of the first block
                r = distance_to_rho(obs.truth.distances, **self.bounds)
                self._est = (np.asarray(obs.truth.angles, float).copy(), r)
        else:
            if self._use_echo is None:
                self._decide()
            meas_a, meas_r = measure(self.params, self.section, obs, q)
            if not m.recurrent:
                c = snapshot_features(meas_a, meas_r, illumination(meas_a, V, obs.powers, self.params.tx_power_w))
                base = pack_rows(meas_a, meas_r)
            else:
                if self._est is None:        # no training block: start on the sorted subspace estimate
                    self._est = (meas_a.copy(), meas_r.copy())
                if self._prev is None:
                    self._prev = self._est
                if m.reacquire_blocks > 0:
                    self._reacquire(meas_a, V, obs.powers)
                est, prev = self._est, self._prev
                c = recurrent_features(est[0], est[1], prev[0], prev[1], meas_a, meas_r,
                                       illumination(est[0], V, obs.powers, self.params.tx_power_w),
                                       np.radians(m.gate_deg))
                base = pack_rows(*est)
            self._diag = {"associated": float(c[:, 6].mean()), "reacquired": float(self._n_reacquired)} \
                if m.recurrent else {}
            if m.validate_echo:
                self._diag.update(echo_used=float(self._use_echo), validation_rsse_subspace_deg=self._val_rsse[0],
                                  validation_rsse_fallback_deg=self._val_rsse[1],
                                  fallback_scene=float(self._fallback_kind == "scene"))
        self._c, self._base = c, base

    def prior(self) -> tuple[np.ndarray, np.ndarray]:
        """The echo-free rank prior (angles [rad], rho), (Q,) each (:func:`rank_prior`)."""
        if self._prior_rows is None:
            self._prior_rows = rank_prior(self.params, self.section, self.n_targets)
        return unpack_rows(self._prior_rows)

    def fallback(self) -> tuple[np.ndarray, np.ndarray]:
        """The echo-free prediction (angles [rad], rho), (Q,) each, chosen by :meth:`_decide`
        (before that: the rank prior)."""
        return self._fallback if self._fallback is not None else self.prior()

    def _fallback_candidates(self, v: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The two echo-free predictions fitted on training blocks ``v`` ``(B, 3, Q)`` (sorted
        true angles, sorted subspace angles, true distances in the angle order): ``prior``, the
        rank prior's angles at the blocks' mean true distance (right where the targets move far
        during inference, as on quick); ``scene``, the blocks' mean q-th target in angle order,
        angle and distance (right where they barely move, as on ci)."""
        rho = lambda d: distance_to_rho(np.asarray(d, float), **self.bounds)  # noqa: E731
        return {"prior": (self.prior()[0], np.full(self.n_targets, rho([v[:, 2].mean()])[0])),
                "scene": (v[:, 0].mean(0), rho(v[:, 2].mean(0)))}

    def _decide(self) -> None:
        """``validate_echo``, decided once at the first inference block from the training blocks
        (their truth is known). The first half of them fits the two echo-free candidates of
        :meth:`_fallback_candidates`, the second half scores them and the block's subspace
        estimates (angle RSSE by assignment, :func:`validation_rsse_deg`). The better candidate,
        refitted on every training block, is the fallback; the echo is used in inference only if
        the subspace estimates beat it. Otherwise every inference prediction is the fallback:
        where the echo does not carry the targets (the paper's link budget) the tracker must not
        invent them. With fewer than two training blocks the echo is used."""
        if not self.m.validate_echo or len(self._val) < 2:
            self._use_echo = True
            return
        v = np.asarray(self._val)                                       # (B, 3, Q)
        first, second = v[: len(v) // 2], v[len(v) // 2:]
        scores = {k: validation_rsse_deg(np.broadcast_to(a, second[:, 0].shape), second[:, 0])
                  for k, (a, _) in self._fallback_candidates(first).items()}
        best = min(scores, key=scores.get)
        self._fallback = self._fallback_candidates(v)[best]
        self._fallback_kind = best
        self._val_rsse = (validation_rsse_deg(second[:, 1], second[:, 0]), scores[best])
        self._use_echo = bool(self._val_rsse[0] < self._val_rsse[1])

    def _reacquire(self, meas_a, V, powers) -> None:
        """Track management (``reacquire_blocks`` > 0): a track with no associated subspace
        estimate for that many blocks in a row jumps to the nearest estimate that no track holds
        and whose direction is lit (illumination >= ``reacquire_illumination``), with zero
        velocity; its distance is kept (LS distances carry little, notebook 05)."""
        m = self.m
        idx, ok = associate(self._est[0], meas_a, np.radians(m.gate_deg))
        self._missed = np.where(ok, 0, self._missed + 1)
        lit = illumination(meas_a, V, powers, self.params.tx_power_w) >= m.reacquire_illumination
        free = np.ones(len(meas_a), bool)
        free[idx[ok]] = False
        free &= lit
        est_a, est_r = self._est[0].copy(), self._est[1].copy()
        prev_a, prev_r = self._prev[0].copy(), self._prev[1].copy()
        n = 0
        for q in np.argsort(-self._missed, kind="stable"):
            if self._missed[q] < m.reacquire_blocks or not free.any():
                break
            cand = np.flatnonzero(free)
            j = cand[np.argmin(np.abs(meas_a[cand] - est_a[q]))]
            est_a[q], prev_a[q], prev_r[q] = meas_a[j], meas_a[j], est_r[q]
            free[j] = False
            self._missed[q] = 0
            n += 1
        self._est, self._prev = (est_a, est_r), (prev_a, prev_r)
        self._n_reacquired = n

    def _norm_rows(self):
        return torch.as_tensor(self.norm_c(self._c), dtype=torch.float32, device=self.device)

    def predict(self, *, n_samples: int | None = None, guidance_weight: float | None = None) -> Prediction:
        if self._c is None:
            raise RuntimeError("observe() a block before predict()")
        if self._use_echo is False:          # validate_echo: the echo failed on the training blocks
            x = pack_rows(*self.fallback())[None]
        elif not self.norm_c.fitted:           # nothing learned yet: the base itself
            draws = np.broadcast_to(np.zeros(3) if self.m.residual else self.norm_x.mean, (1,) + self._base.shape)
            x = (draws + self._base) if self.m.residual else draws
        else:
            kw = {} if n_samples is None else {"n_samples": n_samples}
            if guidance_weight is not None:
                kw["guidance_weight"] = guidance_weight
            self.model.eval()
            with torch.inference_mode():
                y = self._draw(self._norm_rows(), self.sample_generator, **kw)
            x = self.norm_x.inverse(y.cpu().numpy().astype(np.float64))
            if self.m.residual:
                x = x + self._base[None]
        angles, rho = unpack_rows(x)
        distances = np.clip(rho_to_distance(rho, **self.bounds), self.bounds["d_min"], self.bounds["d_max"])
        pred = Prediction(angles, distances)
        point = pred.point()
        if self.m.recurrent:                 # the tracks move on to the prediction of block l+1
            self._prev = self._est
            self._est = (np.asarray(point.angles), distance_to_rho(point.distances, **self.bounds))
        return pred

    def learn(self, next_truth: TargetState) -> None:
        if not self._training:                   # frozen after the training blocks
            return
        x = pack_rows(next_truth.angles, distance_to_rho(next_truth.distances, **self.bounds))
        if not self.m.recurrent:
            x = x[_assign_truth(self._base, next_truth)]
        target = x - self._base if self.m.residual else x
        for c_row, x_row in zip(self._c, target):
            self.buffer.push(c_row, x_row)
        c_raw, x_raw = self.buffer.tensors()
        if not self.norm_c.fitted or (self.m.pretrain_scenes <= 0 and self._training):
            # no pre-training: Norm_c / Norm_x fitted on the online rows so far, frozen after training
            self.norm_c.fit(c_raw.cpu().numpy())
            self.norm_x.fit(x_raw.cpu().numpy())
        ct = torch.as_tensor(self.norm_c(c_raw.cpu().numpy()), dtype=torch.float32, device=self.device)
        xt = torch.as_tensor(self.norm_x(x_raw.cpu().numpy()), dtype=torch.float32, device=self.device)
        self.model.train()
        losses = train_epochs(self._loss, self.optimiser, [xt, ct], epochs=int(self.m.epochs_per_block),
                              batch_size=int(self.m.batch_size), generator=self.train_generator)
        if losses:
            self._diag["train_loss"] = losses[-1]

    def diagnostics(self) -> dict[str, float]:
        return dict(self._diag)

    # checkpoints
    def state_dict(self) -> dict[str, Any]:
        t = lambda a: None if a is None else torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64).copy())  # noqa: E731
        pair = lambda p: None if p is None else [t(p[0]), t(p[1])]  # noqa: E731
        return {
            **learned_state(self),
            "rng": json.dumps(self.rng.bit_generator.state),
            "est": pair(self._est), "prev": pair(self._prev),
            "prev_truth": None if self._prev_truth is None else [t(self._prev_truth.angles), t(self._prev_truth.distances)],
            "c": t(self._c), "base": t(self._base), "training": self._training,
            "missed": torch.from_numpy(self._missed.copy()),
            "prior_rows": t(self._prior_rows), "val": t(np.asarray(self._val).reshape(-1, 3, self.n_targets)),
            "use_echo": self._use_echo, "val_rsse": list(self._val_rsse), "fallback": pair(self._fallback),
            "fallback_kind": self._fallback_kind,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = lambda a: None if a is None else a.numpy().copy()  # noqa: E731
        load_learned_state(self, state)
        self.rng.bit_generator.state = json.loads(state["rng"])
        self._est = None if state["est"] is None else (n(state["est"][0]), n(state["est"][1]))
        self._prev = None if state["prev"] is None else (n(state["prev"][0]), n(state["prev"][1]))
        pt = state["prev_truth"]
        self._prev_truth = None if pt is None else TargetState(n(pt[0]), n(pt[1]))
        self._c, self._base = n(state["c"]), n(state["base"])
        self._training = bool(state["training"])
        self._missed = state["missed"].numpy().astype(np.int64).copy()
        self._prior_rows = n(state["prior_rows"])
        self._val = list(n(state["val"]))
        self._use_echo = state["use_echo"]
        self._val_rsse = tuple(float(v) for v in state["val_rsse"])
        fb = state["fallback"]
        self._fallback = None if fb is None else (n(fb[0]), n(fb[1]))
        self._fallback_kind = str(state["fallback_kind"])


class DDPMPlusTracker(PlusTracker):
    """``ddpm_plus``: a per-target conditional DDPM (the library's Denoiser, state size 3) with
    classifier-free guidance on the stable conditioner of this module."""

    name = "ddpm_plus"
    section = "ddpm_plus"
    sections = frozenset({"ddpm_plus"})

    def __init__(self, params, n_targets: int, *, seed: int, pretrain: bool = True):
        m = params[self.section]
        self.schedule = Schedule(m.n_steps, tau_start=m.tau_start, tau_end=m.tau_end,
                                 device=resolve_device(m.device))
        super().__init__(params, n_targets, seed=seed, pretrain=pretrain)

    def _build_model(self):
        m = self.m
        return Denoiser(3, self.cond_dim, hidden=m.hidden, n_levels=m.n_levels, time_embed_dim=m.time_embed_dim)

    def _loss(self, x, c):
        return ddpm_loss(self.model, self.schedule, x, c, p_drop=self.m.p_drop, generator=self.train_generator)

    def _draw(self, c, gen, *, n_samples: int | None = None, guidance_weight: float | None = None):
        k = int(self.m.n_samples if n_samples is None else n_samples)
        w = float(self.m.guidance_weight if guidance_weight is None else guidance_weight)
        return per_target_sample(self.model, self.schedule, c, n_samples=k, guidance_weight=w, generator=gen,
                             sigma=self.m.sigma)


def per_target_sample(model: Denoiser, schedule: Schedule, conds: torch.Tensor, *, n_samples: int,
                      guidance_weight: float, generator: torch.Generator, sigma: str = "beta") -> torch.Tensor:
    r"""K draws for each of G conditioners ``(G, d_c)`` -> ``(K, G, state_dim)``: the one guided
    sampling loop (:func:`rfstudy.models.sampling.guided_sample`, eq:reverese_DDPM with the score
    of eq:ddpm_score) on the rows of all G conditioners at once, row i G + j sample i of
    conditioner j, through the denoiser's plain forward (each row its own conditioner)."""
    g, d, k = conds.shape[0], model.state_dim, int(n_samples)
    c = conds.repeat(k, 1)

    def denoise(x, t, unconditional):
        tt = torch.full((k * g,), t, device=conds.device, dtype=torch.long)
        return model(x, tt, c), (model(x, tt, None) if unconditional else None)

    x = guided_sample(denoise, DDPMScheduler(schedule, sigma=sigma), (k * g, d), guidance_weight=guidance_weight,
                      generator=generator, device=conds.device)
    return x.view(k, g, d)


class CNNPlusTracker(PlusTracker):
    """``cnn_plus``: the library's CNN regressor on the same per-target rows (K = 1)."""

    name = "cnn_plus"
    section = "cnn_plus"
    sections = frozenset({"cnn_plus"})

    def _build_model(self):
        return CNNRegressor(3, kernel_size=self.m.kernel_size)

    def _loss(self, x, c):
        return cnn_loss(self.model, x, c)

    def _draw(self, c, gen, **_):
        return self.model(c)[None]

"""The ``ddpm_plus`` and ``cnn_plus`` trackers, assembled from the parts of
:mod:`rfstudy.trackers.plus.components` and the rows of :mod:`rfstudy.trackers.plus.rows`, with
one model head each (:class:`DDPMPlusTracker`: the library's Denoiser with classifier-free
guidance; :class:`CNNPlusTracker`: the library's CNN regressor). The design is in the docstring
of :mod:`rfstudy.trackers.plus`; pre-training and its caches live in the study layer
(:mod:`rfstudy.study.pretraining`), called before a run's first block."""
from __future__ import annotations

import json
from typing import Any, ClassVar

import numpy as np
import torch

from rfstudy.core.types import Observation, Prediction, TargetState
from rfstudy.estimators.beams import BeamSelector
from rfstudy.estimators.features import distance_to_rho, rho_to_distance, state_bounds
from rfstudy.models import ReplayBuffer, adam, generator, init_parameters_, resolve_device, train_epochs
from rfstudy.models.cnn import CNNRegressor, cnn_loss
from rfstudy.models.ddpm import Denoiser, Schedule, ddpm_loss
from rfstudy.models.sampling import DDPMScheduler, guided_sample, needs_unconditional
from rfstudy.sim.array import illumination
from rfstudy.trackers.base import Tracker
from rfstudy.trackers.learned import learned_state, load_learned_state
from rfstudy.trackers.plus.components import EchoGate, FrozenNorm, SubspaceDetector, TrackStore, assign_truth
from rfstudy.trackers.plus.history import CVHistory, history_features
from rfstudy.trackers.plus.rows import (FEATURES_RECURRENT, FEATURES_SNAPSHOT, pack_rows, recurrent_features,
                                        snapshot_features, training_rows, unpack_rows)


class PlusTracker(Tracker):
    """What :class:`DDPMPlusTracker` and :class:`CNNPlusTracker` share: the detector, the track
    store, the echo gate, the frozen normalisers, the replay buffer and the online phase; a
    subclass gives the model head (:meth:`_build_model`, :meth:`loss`, :meth:`_draw`).

    A tracker whose section has ``pretrain_scenes`` > 0 starts from pre-trained weights that
    :func:`rfstudy.study.closed_loop.build_tracker` gives it (:meth:`load_pretrained`);
    ``bare=True`` builds one without them (the rollouts of the pre-training)."""

    # tracks carry the target order of block 0 through the recursion, but the association is on
    # angle only and tracks swap where targets cross: scored by assignment (the table has both)
    keeps_identity = False
    section: ClassVar[str]

    def __init__(self, params, n_targets: int, *, seed: int, bare: bool = False):
        super().__init__(params, n_targets, seed=seed)
        m, p = params[self.section], params.plus
        self.m, self.plus = m, p            # the model's own section; the rows, tracks and pre-training they share
        self.device = resolve_device(m.device)
        self.bounds = state_bounds(params)
        self.d_range = float(np.log(self.bounds["d_max"] / self.bounds["d_min"]))
        self.history = (CVHistory(params, n_targets, window=p.history_blocks, bounds=self.bounds, seed=seed)
                        if p.base_tracker == "cv" else None)
        self.cond_dim = (len(history_features(p.history_blocks)) if self.history is not None
                         else len(FEATURES_RECURRENT if p.recurrent else FEATURES_SNAPSHOT))
        self.norm_c = FrozenNorm(self.cond_dim, params.features.ema_eps)
        self.norm_x = FrozenNorm(3, params.features.ema_eps)
        self.selector = BeamSelector(params)
        self.detector = SubspaceDetector(params)
        self.tracks = TrackStore(n_targets, gate_deg=p.gate_deg, reacquire_blocks=p.reacquire_blocks,
                                 reacquire_illumination=p.reacquire_illumination)
        self.gate = EchoGate(n_targets, self.bounds, enabled=p.validate_echo)
        self.buffer = ReplayBuffer(m.buffer_size, [self.cond_dim, 3], device=self.device)
        s_train, s_sample, s_prior = (int(s) for s in np.random.SeedSequence([self.seed, 14]).generate_state(3))
        self.train_generator = generator(s_train, self.device)
        self.sample_generator = generator(s_sample, self.device)
        self.rng = np.random.default_rng(s_prior)
        self.pretrain_info: dict[str, float] = {}
        #: True until :meth:`load_pretrained` gives the weights a section with pre-training needs
        self.needs_pretraining = (not bare) and p.pretrain_scenes > 0
        if bare or self.needs_pretraining:     # the weights come from the pre-training
            self.model = self.fresh_model(0)
        else:
            self.model = self.fresh_model(int(np.random.SeedSequence([self.seed, 15]).generate_state(1)[0]))
        self.optimiser = adam(self.model.parameters(), lr=m.lr, kind=params.optim.adam)
        self.reset_tracks()
        self._training = True
        self._diag: dict[str, float] = {}

    # model head (subclasses)
    def _build_model(self) -> torch.nn.Module:
        raise NotImplementedError

    def loss(self, model: torch.nn.Module, x, c, gen: torch.Generator):
        """The head's training loss of ``model`` on a minibatch (``gen``: its random draws)."""
        raise NotImplementedError

    def _draw(self, c: torch.Tensor, gen: torch.Generator, **kw) -> torch.Tensor:
        """Normalised state draws ``(K, Q, 3)`` for normalised conditioner rows ``c`` ``(Q, d_c)``."""
        raise NotImplementedError

    def fresh_model(self, seed: int) -> torch.nn.Module:
        return init_parameters_(self._build_model(), generator(seed)).to(self.device)

    # what the study layer gives
    def load_pretrained(self, cached: dict[str, Any]) -> None:
        """The pre-trained weights and frozen normalisers (:func:`rfstudy.study.pretraining.pretrained`)."""
        self.model.load_state_dict(cached["model"])
        self.norm_c.load_state_dict(cached["norm_c"])
        self.norm_x.load_state_dict(cached["norm_x"])
        self.pretrain_info = {k: cached[k] for k in ("simulate_s", "train_s", "rollout_s", "rows", "loss")}
        self.needs_pretraining = False

    def rehearse(self, c, x) -> None:
        """Rehearsal (``rehearsal_rows``): that many pre-training rows ``c``, ``x``, drawn once from
        the pre-training seed (the same for every evaluation seed), fill the replay buffer before
        the online phase, so the online epochs adapt the model to the scene without forgetting the
        prior of the pre-training scenes; the scene's own rows push them out as they arrive."""
        n = min(int(self.plus.rehearsal_rows), len(c), self.buffer.capacity)
        pick = np.random.default_rng([int(self.plus.pretrain_seed), 17]).choice(len(c), size=n, replace=False)
        for i in np.sort(pick):
            self.buffer.push(c[i], x[i])

    def reset_tracks(self) -> None:
        """Forget every track (a new scene)."""
        self.tracks.reset()
        self.gate.reset()
        if self.history is not None:
            self.history.reset()
        self._prev_truth: TargetState | None = None
        self._c: np.ndarray | None = None          # (Q, d_c) conditioner rows of the last block
        self._base: np.ndarray | None = None       # (Q, 3) base rows

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The conditioner rows ``(Q, d_c)`` and base rows ``(Q, 3)`` of the last observed block."""
        return self._c, self._base

    # the loop
    def observe(self, obs: Observation) -> None:
        if self.needs_pretraining:
            raise RuntimeError(f"{self.name} with plus.pretrain_scenes > 0 has no pre-trained weights: "
                               "build it with rfstudy.study.closed_loop.build_tracker")
        p, q = self.plus, self.n_targets
        self._training = bool(obs.training)
        V = self.selector.vectors(obs.beams)
        tracks = self.tracks
        if self.history is not None:      # rows on the cv tracks, the same in training and inference
            c, base = self.history.observe(obs, V)
            if obs.training and obs.truth is not None:
                if p.validate_echo:
                    self.gate.record(obs.truth, self.history.detections[:, 0])
            else:
                if self.gate.use_echo is None:
                    self.gate.decide()
                self._diag = {"associated": float(self.history.cv.associated.mean()),
                              "restarts": float(self.history.cv.n_restarts)}
                if p.validate_echo:
                    self._diag.update(self.gate.diagnostics())
        elif obs.training and obs.truth is not None:
            prev = self._prev_truth if self._prev_truth is not None else obs.truth
            c, base, meas_a = training_rows(self.params, obs, prev, self.rng)
            if p.validate_echo:   # the block's subspace estimate against its truth (sorted angles)
                self.gate.record(obs.truth, meas_a)
            self._prev_truth = obs.truth
            if tracks.est is None:            # tracks start from the truth of the first block
                r = distance_to_rho(obs.truth.distances, **self.bounds)
                tracks.est = (np.asarray(obs.truth.angles, float).copy(), r)
        else:
            if self.gate.use_echo is None:
                self.gate.decide()
            meas_a, meas_r = self.detector(obs, q)
            if not p.recurrent:
                c = snapshot_features(meas_a, meas_r, illumination(meas_a, V, obs.powers, self.params.tx_power_w))
                base = pack_rows(meas_a, meas_r)
            else:
                if tracks.est is None:        # no training block: start on the sorted subspace estimate
                    tracks.est = (meas_a.copy(), meas_r.copy())
                if tracks.prev is None:
                    tracks.prev = tracks.est
                if p.reacquire_blocks > 0:
                    tracks.reacquire(meas_a, illumination(meas_a, V, obs.powers, self.params.tx_power_w)
                                     >= p.reacquire_illumination)
                est, prev = tracks.est, tracks.prev
                c = recurrent_features(est[0], est[1], prev[0], prev[1], meas_a, meas_r,
                                       illumination(est[0], V, obs.powers, self.params.tx_power_w),
                                       np.radians(p.gate_deg))
                base = pack_rows(*est)
            self._diag = {"associated": float(c[:, 6].mean()), "reacquired": float(tracks.n_reacquired)} \
                if p.recurrent else {}
            if p.validate_echo:
                self._diag.update(self.gate.diagnostics())
        self._c, self._base = c, base

    def _norm_rows(self):
        return torch.as_tensor(self.norm_c(self._c), dtype=torch.float32, device=self.device)

    def predict(self, *, n_samples: int | None = None, guidance_weight: float | None = None) -> Prediction:
        if self._c is None:
            raise RuntimeError("observe() a block before predict()")
        if self.gate.use_echo is False:          # validate_echo: the echo failed on the training blocks
            x = pack_rows(*self.gate.fallback())[None]
        elif not self.norm_c.fitted:           # nothing learned yet: the base itself
            draws = np.broadcast_to(np.zeros(3) if self.plus.residual else self.norm_x.mean, (1,) + self._base.shape)
            x = (draws + self._base) if self.plus.residual else draws
        else:
            kw = {} if n_samples is None else {"n_samples": n_samples}
            if guidance_weight is not None:
                kw["guidance_weight"] = guidance_weight
            self.model.eval()
            with torch.inference_mode():
                y = self._draw(self._norm_rows(), self.sample_generator, **kw)
            x = self.norm_x.inverse(y.cpu().numpy().astype(np.float64))
            if self.plus.residual:
                x = x + self._base[None]
            if self.plus.distance_from == "base" and self.plus.base_tracker == "cv":   # plus.distance_from: the track's
                x = x.copy()
                x[..., 2] = self._base[None, :, 2]
        angles, rho = unpack_rows(x)
        # rho in [0, 1] is [d_min, d_max]: clipped first, so a wild draw (an echo without targets) is not exp's overflow
        distances = np.clip(rho_to_distance(np.clip(rho, 0.0, 1.0), **self.bounds), self.bounds["d_min"], self.bounds["d_max"])
        pred = Prediction(angles, distances, rule=getattr(self.m, "point", "mean"))   # ddpm_plus.point
        if self.plus.recurrent:                 # the tracks move on to the prediction of block l+1
            point = pred.point()
            self.tracks.advance(point.angles, distance_to_rho(point.distances, **self.bounds))
        return pred

    def learn(self, next_truth: TargetState) -> None:
        if not self._training:                   # frozen after the training blocks
            return
        x = pack_rows(next_truth.angles, distance_to_rho(next_truth.distances, **self.bounds))
        if not self.plus.recurrent:          # label of row q: the true target assigned to base row q
            x = x[assign_truth(unpack_rows(self._base)[0], next_truth)]
        target = x - self._base if self.plus.residual else x
        for c_row, x_row in zip(self._c, target):
            self.buffer.push(c_row, x_row)
        c_raw, x_raw = self.buffer.tensors()
        if not self.norm_c.fitted or (self.plus.pretrain_scenes <= 0 and self._training):
            # no pre-training: Norm_c / Norm_x fitted on the online rows so far, frozen after training
            self.norm_c.fit(c_raw.cpu().numpy())
            self.norm_x.fit(x_raw.cpu().numpy())
        ct = torch.as_tensor(self.norm_c(c_raw.cpu().numpy()), dtype=torch.float32, device=self.device)
        xt = torch.as_tensor(self.norm_x(x_raw.cpu().numpy()), dtype=torch.float32, device=self.device)
        self.model.train()
        losses = train_epochs(lambda xb, cb: self.loss(self.model, xb, cb, self.train_generator), self.optimiser,
                              [xt, ct], epochs=int(self.m.epochs_per_block), batch_size=int(self.m.batch_size),
                              generator=self.train_generator)
        if losses:
            self._diag["train_loss"] = losses[-1]

    def diagnostics(self) -> dict[str, float]:
        return dict(self._diag)

    # checkpoints
    def state_dict(self) -> dict[str, Any]:
        t = lambda a: None if a is None else torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64).copy())  # noqa: E731
        return {
            **learned_state(self),
            "rng": json.dumps(self.rng.bit_generator.state),
            "tracks": self.tracks.state_dict(), "gate": self.gate.state_dict(),
            "prev_truth": None if self._prev_truth is None else [t(self._prev_truth.angles), t(self._prev_truth.distances)],
            "c": t(self._c), "base": t(self._base), "training": self._training,
            **({"history": self.history.state_dict()} if self.history is not None else {}),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = lambda a: None if a is None else a.numpy().copy()  # noqa: E731
        load_learned_state(self, state)
        self.needs_pretraining = False               # the weights come with the state
        self.rng.bit_generator.state = json.loads(state["rng"])
        self.tracks.load_state_dict(state["tracks"])
        self.gate.load_state_dict(state["gate"])
        pt = state["prev_truth"]
        self._prev_truth = None if pt is None else TargetState(n(pt[0]), n(pt[1]))
        self._c, self._base = n(state["c"]), n(state["base"])
        self._training = bool(state["training"])
        if self.history is not None:
            self.history.load_state_dict(state["history"])


class DDPMPlusTracker(PlusTracker):
    """``ddpm_plus``: a per-target conditional DDPM (the library's Denoiser, state size 3) with
    classifier-free guidance on the stable conditioner."""

    name = "ddpm_plus"
    section = "ddpm_plus"
    sections = frozenset({"plus", "ddpm_plus", "cv", "optim"})

    def __init__(self, params, n_targets: int, *, seed: int, bare: bool = False):
        m = params[self.section]
        self.schedule = Schedule(m.n_steps, tau_start=m.tau_start, tau_end=m.tau_end,
                                 device=resolve_device(m.device))
        super().__init__(params, n_targets, seed=seed, bare=bare)

    def _build_model(self):
        m = self.m
        return Denoiser(3, self.cond_dim, hidden=m.hidden, n_levels=m.n_levels, time_embed_dim=m.time_embed_dim)

    def loss(self, model, x, c, gen):
        return ddpm_loss(model, self.schedule, x, c, p_drop=self.m.p_drop, generator=gen)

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
    conditioner j, through the denoiser's planned forward (:meth:`Denoiser.forward_planned_rows`:
    the time and conditioner embeddings computed once per call, not once per step)."""
    g, d, k = conds.shape[0], model.state_dim, int(n_samples)
    guided = needs_unconditional(guidance_weight)
    with torch.inference_mode():
        plan = model.sampling_plan(schedule.n_steps, torch.cat([conds, model.null_cond[None]]) if guided else conds)

    def denoise(x, t, unconditional):
        eps_c = model.forward_planned_rows(x, t, plan, n_conds=g)
        return eps_c, (model.forward_planned_rows(x, t, plan, first=g, n_conds=1) if unconditional else None)

    x = guided_sample(denoise, DDPMScheduler(schedule, sigma=sigma), (k * g, d), guidance_weight=guidance_weight,
                      generator=generator, device=conds.device)
    return x.view(k, g, d)


class CNNPlusTracker(PlusTracker):
    """``cnn_plus``: the library's CNN regressor on the same per-target rows (K = 1)."""

    name = "cnn_plus"
    section = "cnn_plus"
    sections = frozenset({"plus", "cnn_plus", "cv", "optim"})

    def _build_model(self):
        return CNNRegressor(3, kernel_size=self.m.kernel_size)

    def loss(self, model, x, c, gen):
        return cnn_loss(model, x, c, self.m.loss)

    def _draw(self, c, gen, **_):
        return self.model(c)[None]

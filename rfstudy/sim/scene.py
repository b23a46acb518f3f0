r"""The sensing scene of Section II and IV: Q point targets of three types and N_c clutter patches,
advanced block by block (Table II; docs/decisions.md, decisions 3-5).

A :class:`Scene` owns two generators built from its seed, one for the targets and one for the
clutter, and never draws from anything else: its trajectories, reflectivities and clutter are the
same whatever beams are transmitted (common random numbers, decision 6). Probing symbols and
noise of block l come from the per-block streams ``[seed, 1, l]`` and ``[seed, 2, l]``
(:mod:`rfstudy.core.seeds`), drawn in :func:`simulate_block`, the one place a block is simulated.
:class:`BlockWalk` is the one walk over blocks (Algorithm 1 lines 4-5 and the scene's motion):
block l under the beams set for it, then the scene moves on to block l+1; the closed loop, the
pre-training scenes, the per-block bounds of the sweep and the fixed-beam simulations all walk
their scenes with it.

Mobility (study decision 4), per block of duration :math:`T_\mathrm{blk} = N T_s`:

.. math:: \mathbf v_{l+1} = \mathbf R(\omega_l)\mathbf v_l + \mathbf a_l T_\mathrm{blk},\quad
          \mathbf p_{l+1} = \mathbf p_l + \mathbf R(\omega_l)\mathbf v_l T_\mathrm{blk}
          + \tfrac12 \mathbf a_l T_\mathrm{blk}^2,\quad \mathbf a_l \sim \mathcal N(0, \sigma_a^2 I_2)

with a random turn of angle :math:`\Delta\sim\mathcal N(0,\sigma_\mathrm{turn}^2)` started with the
type's probability and spread as :math:`\omega_l = \Delta/D` over D blocks; positions are reflected
at the edges of the annular sector :math:`r\in[r_\min, R_\mathrm{cell}]`,
:math:`\theta\in[-\pi/3,\pi/3]` (the velocity component normal to the edge flips sign).

*Length.* One module for the scene on purpose: targets, clutter and the one block simulation
share the scene's two generators and their draw order (common random numbers), which a split
would spread over several files.

Reflectivity (study decision 5): :math:`\beta_{q,l} = 10^{\Delta_\mathrm{dB}/20} g_{q,l} A_{q,l}
e^{j\phi_{q,l}}`, :math:`g = (\lambda/4\pi d)^2`, with the log-amplitude AR(1)
:math:`a_{l+1} = \bar a + \rho_A (a_l - \bar a) + \sigma w_l` in dB around the nominal level
:math:`\bar a = 20\log_{10}|\tilde\beta_{q,1}|`, :math:`\tilde\beta_{q,1}\sim\mathcal{CN}(0,1)`,
transient aspect-gated glints, and the phase :math:`\phi_{l+1} = \phi_l + \dot\phi_{l+1} + \pi b_l`
with the phase velocity :math:`\dot\phi_{l+1} = \rho_\phi\dot\phi_l + \sigma_{\dot\phi} w'_l` and
rare sign flips :math:`b_l\sim\mathrm{Bernoulli}`. Doppler :math:`f' = 2 v_r/\lambda` with the
radial velocity :math:`v_r = \dot d`.

Clutter (study decision 3): :math:`\gamma_{p,l} = c\,k_p\alpha_{p,l}`, :math:`k_p = (\lambda/4\pi
d_p)^2`, :math:`\alpha_{p,l} = \rho_c\alpha_{p,l-1} + \sqrt{1-\rho_c^2}w_{p,l}`, a fixed Doppler
:math:`\bar f'_p\sim\mathcal N(0,\sigma_f^2)`, and c chosen so that the mean received clutter power
per receive antenna per slot, summed over patches, is ``clutter.total_power_dbm``.

*Length.* Over 400 lines on purpose: the targets' motion and reflectivity, the clutter and the
walk over blocks share one scene state and its seed streams (the common random numbers), which
one module keeps together.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import pandas as pd
import torch

from rfstudy.sim import echo as _echo
from rfstudy.sim.array import codebook as _codebook, codebook_angles, steering
from rfstudy.core import seeds
from rfstudy.core.params import dbm_to_w
from rfstudy.core.types import Observation, TargetState

TYPES = ("pedestrian", "car", "drone")
_TYPE_KEYS = ("speed_mps", "turn_prob", "turn_std_deg", "log_amp_std_db", "glint_prob", "glint_db",
              "phase_ar", "phase_velocity_std_deg", "sign_flip_prob")
LOG_AMP_NOISE = ("stationary", "innovation")    # scene.log_amp_noise
POWER_REFERENCES = ("block", "isotropic")       # clutter.power_reference
INITIAL_BEAMS = ("spread", "random")            # system.initial_beams


def _wrap(x):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(x) + np.pi) % (2.0 * np.pi) - np.pi


def split_types(n_targets: int) -> np.ndarray:
    """Target types of Q targets, split over the three types as evenly as possible (Section IV).

    Target q gets ``TYPES[q % 3]``, so every count is floor(Q/3) or ceil(Q/3) and the types are
    interleaved over the initial angle grid.
    """
    return np.array(TYPES, dtype=object)[np.arange(int(n_targets)) % len(TYPES)].astype(str)


def two_way_attenuation(distance, wavelength: float) -> np.ndarray:
    r"""Two-way free-space amplitude attenuation :math:`g = (\lambda / 4\pi d)^2` (Section IV)."""
    return (wavelength / (4.0 * np.pi * np.asarray(distance, dtype=float))) ** 2


def initial_beams(params, rng: np.random.Generator | None = None) -> np.ndarray:
    """Codebook indices of the M_s beams of block 0, per ``system.initial_beams``.

    ``spread``: M_s beams evenly spaced (in beam index, i.e. in sin theta) over the codebook beams
    that point into the sector |theta| <= pi/3 (the M_s beams nearest broadside if fewer point
    there). ``random``: M_s distinct in-sector beams drawn from ``rng``. Returned sorted ascending.
    """
    s = params.system
    m, n = s.n_beams, s.codebook_size
    angles = codebook_angles(n)
    inside = np.flatnonzero(np.abs(angles) <= params.sector_half_width + 1e-12)
    if inside.size < m:
        inside = np.sort(np.argsort(np.abs(angles), kind="stable")[:m])
    kind = s.initial_beams
    if kind == "spread":
        return inside[np.round(np.linspace(0, inside.size - 1, m)).astype(int)]
    if kind == "random":
        if rng is None:
            raise ValueError("initial_beams='random' needs a generator rng")
        return np.sort(rng.choice(inside, size=m, replace=False))
    raise ValueError(f"unknown initial beams {kind!r}; known: {INITIAL_BEAMS}")


class Scene:
    """Q moving targets and N_c clutter patches of one seed, advanced block by block.

    Parameters
    ----------
    params : rfstudy.core.params.Params
    n_targets : Q; defaults to ``params.scene.n_targets``.
    seed : builds the scene's own generators (targets ``[seed, 0, 0]``, clutter ``[seed, 0, 1]``).

    Attributes
    ----------
    types : (Q,) str, "pedestrian" | "car" | "drone".
    block : the current block index l (0-based).
    """

    def __init__(self, params, n_targets: int | None = None, *, seed: int):
        self.params = params
        self.seed = int(seed)
        q = int(params.scene.n_targets if n_targets is None else n_targets)
        if q < 1:
            raise ValueError(f"a scene needs at least one target, got Q = {q}")
        sc, cl, sy = params.scene, params.clutter, params.system
        if sc.log_amp_noise not in LOG_AMP_NOISE:
            raise ValueError(f"unknown scene.log_amp_noise {sc.log_amp_noise!r}; known: {LOG_AMP_NOISE}")
        if cl.power_reference not in POWER_REFERENCES:
            raise ValueError(f"unknown clutter.power_reference {cl.power_reference!r}; known: {POWER_REFERENCES}")
        self.n_targets = q
        self.types = split_types(q)
        self.block = 0
        self.wavelength = params.wavelength
        self.block_duration = sy.n_slots * sy.slot_duration_s          # T_blk = N T_s
        self.r_min, self.r_max, self.half_width = sy.r_min_m, sy.r_cell_m, params.sector_half_width
        self.offset = 10.0 ** (sy.reflectivity_offset_db / 20.0)         # reflectivity offset (amplitude)
        # per-target constants of Table II, (Q,) each
        table = {k: np.array([sc.types[t][k] for t in self.types], dtype=float) for k in _TYPE_KEYS}
        self._speed = table["speed_mps"]
        self._turn_prob, self._turn_std = table["turn_prob"], np.radians(table["turn_std_deg"])
        rho_a = sc.log_amp_ar
        innov = np.sqrt(1.0 - rho_a ** 2) if sc.log_amp_noise == "stationary" else 1.0
        self._rho_a, self._amp_innov_db = rho_a, table["log_amp_std_db"] * innov
        self._glint_prob, self._glint_step_db = table["glint_prob"], table["glint_db"]
        self._rho_phi, self._phi_vel_std = table["phase_ar"], np.radians(table["phase_velocity_std_deg"])
        self._flip_prob = table["sign_flip_prob"]
        self._accel_std, self._turn_blocks = sc.acceleration_std_mps2, int(sc.turn_duration_blocks)
        self._jitter, self._follow = np.radians(sc.heading_jitter_deg), sc.heading_follow
        self._glint_gate = np.radians(sc.glint_aspect_deg)

        self._rng, self._rng_c = seeds.scene_generators(self.seed)      # [seed, 0, 0], [seed, 0, 1]
        rng = self._rng
        # initial state: angles on the uniform grid of cell centres over [-pi/3, pi/3], d ~ U[r_min, R_cell]
        w = self.half_width
        theta0 = -w + (np.arange(q) + 0.5) * (2.0 * w / q)
        d0 = rng.uniform(self.r_min, self.r_max, q)
        self._pos = np.stack([d0 * np.cos(theta0), d0 * np.sin(theta0)], axis=1)   # (Q, 2), x = boresight
        course = rng.uniform(-np.pi, np.pi, q)                                      # velocity direction
        self._vel = self._speed[:, None] * np.stack([np.cos(course), np.sin(course)], axis=1)
        self._heading = course.copy()                                               # body heading psi
        self._turn_rate = np.zeros(q)
        self._turn_left = np.zeros(q, dtype=np.int64)
        beta0 = (rng.standard_normal(q) + 1j * rng.standard_normal(q)) / np.sqrt(2.0)   # ~ CN(0, 1)
        self._amp_nominal_db = 20.0 * np.log10(np.abs(beta0))
        self._amp_db = self._amp_nominal_db.copy()
        self._glint_db = np.zeros(q)
        self._phase = np.angle(beta0)
        self._phase_vel = np.zeros(q)
        # clutter: fixed angles, distances and Dopplers; alpha_0 ~ CN(0, 1) (the AR(1)'s stationary law)
        npch = int(cl.n_patches)
        rc = self._rng_c
        self._c_angle = rc.uniform(-w, w, npch)
        self._c_dist = rc.uniform(self.r_min, self.r_max, npch)
        self._c_doppler = rc.normal(0.0, cl.doppler_std_hz, npch)
        self._c_alpha = (rc.standard_normal(npch) + 1j * rc.standard_normal(npch)) / np.sqrt(2.0)
        self._rho_c = cl.ar_coef
        self._c_k = two_way_attenuation(self._c_dist, self.wavelength)                # k_p
        self._c_power = dbm_to_w(cl.total_power_dbm)
        self._c_reference = cl.power_reference
        self._c_a_t = steering(self._c_angle, sy.n_tx)                                  # (N_c, Nt)

    # ------------------------------------------------------------------ observables of block l
    @property
    def angles(self) -> np.ndarray:
        """theta_q of the current block [rad], (Q,)."""
        return np.arctan2(self._pos[:, 1], self._pos[:, 0])

    @property
    def distances(self) -> np.ndarray:
        """d_q of the current block [m], (Q,)."""
        return np.hypot(self._pos[:, 0], self._pos[:, 1])

    @property
    def radial_velocity(self) -> np.ndarray:
        """v_r = d'(t) [m/s], (Q,)."""
        return np.einsum("qi,qi->q", self._pos, self._vel) / self.distances

    @property
    def amplitude_db(self) -> np.ndarray:
        """20 log10 A_q of the current block (log-amplitude AR state plus glint) [dB], (Q,)."""
        return self._amp_db + self._glint_db

    @property
    def glint(self) -> np.ndarray:
        """Whether a glint scales A_q in the current block, (Q,) bool."""
        return self._glint_db > 0

    @property
    def phase(self) -> np.ndarray:
        """phi_q of the current block [rad], (Q,)."""
        return self._phase.copy()

    @cached_property
    def codebook(self) -> np.ndarray:
        """The DFT codebook C_s of ``system.codebook_size`` beams, ``(N_s, N_t)`` (rfstudy.sim.array.codebook)."""
        return _codebook(self.params.system.codebook_size, self.params.system.n_tx)

    def truth(self) -> TargetState:
        """The true state (angles [rad], distances [m]) of the current block."""
        return TargetState(self.angles, self.distances)

    def target_scatterers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r"""Angles [rad], complex coefficients :math:`\beta_q` (offset applied) and Dopplers
        :math:`f'_q = 2 v_r/\lambda` [Hz] of the Q targets in the current block, each (Q,)."""
        g = two_way_attenuation(self.distances, self.wavelength)                    # g = (lambda/4 pi d)^2
        beta = self.offset * g * 10.0 ** (self.amplitude_db / 20.0) * np.exp(1j * self._phase)
        return self.angles, beta, 2.0 * self.radial_velocity / self.wavelength

    def clutter_scale(self, X=None) -> float:
        r"""The factor c of :math:`\gamma_p = c k_p \alpha_p` (study decision 3).

        ``block``: :math:`c^2 = P_c N_r N / \sum_p k_p^2 \|\mathbf a_t(\varphi_p)^H X\|^2`, so that
        :math:`E\,\|\sum_p \gamma_p \mathbf a_r \mathbf a_t^H X\|^2/(N_r N)` summed over patches
        (cross terms averaged out by the independent alpha_p, E|alpha_p|^2 = 1) equals P_c.
        ``isotropic``: the same under :math:`E[\mathbf s\mathbf s^H] = (P_\mathrm{Tx}/N_t) I`, i.e.
        :math:`c^2 = P_c N_r N_t / (P_\mathrm{Tx}\sum_p k_p^2)`, independent of X.
        """
        n_rx, n_tx = self.params.system.n_rx, self.params.system.n_tx
        if self._c_k.size == 0:
            return 0.0
        if self._c_reference == "isotropic":
            denom = self.params.tx_power_w * np.sum(self._c_k ** 2) / (n_rx * n_tx)
        else:
            X = np.asarray(X)
            illum = np.sum(np.abs(self._c_a_t.conj() @ X) ** 2, axis=1)            # ||a_t^H X||^2 per patch
            denom = np.sum(self._c_k ** 2 * illum) / (n_rx * X.shape[1])
        return float(np.sqrt(self._c_power / denom)) if denom > 0 else 0.0

    def clutter_scatterers(self, X=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r"""Angles :math:`\varphi_p` [rad], coefficients :math:`\gamma_p = c k_p \alpha_p` scaled to
        the profile's clutter power under X (see :meth:`clutter_scale`), Dopplers [Hz], each (N_c,)."""
        gamma = self.clutter_scale(X) * self._c_k * self._c_alpha
        return self._c_angle.copy(), gamma, self._c_doppler.copy()

    def clutter_powers(self, X=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r"""Angles [rad], coefficient variances :math:`E|\gamma_p|^2 = (c k_p)^2` (E|alpha_p|^2 = 1) and
        Dopplers [Hz] of the patches under X: the clutter as known-covariance interference
        (:mod:`rfstudy.estimators.bounds`)."""
        return self._c_angle.copy(), (self.clutter_scale(X) * self._c_k) ** 2, self._c_doppler.copy()

    def echo(self, X, *, rng: np.random.Generator | None, targets: bool = True, clutter: bool = True,
             noise: bool = True) -> np.ndarray:
        """The echo R_l (N_r, N) of eq:vector-echo-mono-dopp under the transmit matrix X (N_t, N).

        ``targets`` / ``clutter`` / ``noise`` switch each term; ``rng`` draws the noise.
        """
        parts = []
        if targets:
            parts.append(self.target_scatterers())
        if clutter:
            parts.append(self.clutter_scatterers(X))
        if parts:
            ang, gain, dop = (np.concatenate(x) for x in zip(*parts))
        else:
            ang, gain, dop = np.zeros(0), np.zeros(0, complex), np.zeros(0)
        sy = self.params.system
        return _echo.echo(X, ang, gain, dop, n_rx=sy.n_rx, slot_duration=sy.slot_duration_s,
                          noise_power=self.params.noise_power_w if noise else 0.0, rng=rng)

    # ------------------------------------------------------------------ evolution
    def advance(self) -> None:
        """Move to block l+1: mobility, reflectivity and the clutter AR(1), all vectorised over
        targets and patches, drawing a fixed number of variates from the scene's own generators."""
        q, rng, T = self.n_targets, self._rng, self.block_duration
        accel = self._accel_std * rng.standard_normal((q, 2))                      # a_l ~ N(0, sigma_a^2 I)
        turn_u, turn_angle = rng.random(q), self._turn_std * rng.standard_normal(q)
        jitter = self._jitter * rng.standard_normal(q)
        amp_w, glint_u = rng.standard_normal(q), rng.random(q)
        phase_w, flip_u = rng.standard_normal(q), rng.random(q)

        # 1. random turns: Delta ~ N(0, sigma_turn^2) spread as omega = Delta / D over D blocks
        start = turn_u < self._turn_prob
        self._turn_rate = np.where(start, turn_angle / self._turn_blocks, self._turn_rate)
        self._turn_left = np.where(start, self._turn_blocks, self._turn_left)
        omega = np.where(self._turn_left > 0, self._turn_rate, 0.0)
        self._turn_left = np.maximum(self._turn_left - 1, 0)
        c, s = np.cos(omega), np.sin(omega)
        v = np.stack([c * self._vel[:, 0] - s * self._vel[:, 1], s * self._vel[:, 0] + c * self._vel[:, 1]], 1)
        # 2. nearly-constant velocity: p += v T + a T^2 / 2, v += a T
        pos = self._pos + v * T + 0.5 * accel * T ** 2
        v = v + accel * T
        self._pos, self._vel = self._reflect(pos, v)
        # 3. body heading follows the velocity direction smoothly, with jitter
        course = np.arctan2(self._vel[:, 1], self._vel[:, 0])
        self._heading = _wrap(self._heading + self._follow * _wrap(course - self._heading) + jitter)

        # 4. log-amplitude AR(1) in dB around the nominal level
        self._amp_db = (self._amp_nominal_db + self._rho_a * (self._amp_db - self._amp_nominal_db)
                        + self._amp_innov_db * amp_w)
        # 5. aspect-gated glints: aspect within glint_aspect of broadside (heading ⟂ line of sight)
        aspect = _wrap(self._heading - self.angles)
        gated = np.abs(np.abs(aspect) - np.pi / 2) < self._glint_gate
        self._glint_db = np.where(gated & (glint_u < self._glint_prob), self._glint_step_db, 0.0)
        # 6. phase: AR(1) phase velocity, integrated, with rare sign flips (phi += pi)
        self._phase_vel = self._rho_phi * self._phase_vel + self._phi_vel_std * phase_w
        self._phase = _wrap(self._phase + self._phase_vel + np.pi * (flip_u < self._flip_prob))

        # 7. clutter: alpha_p <- rho_c alpha_p + sqrt(1 - rho_c^2) w_p, w_p ~ CN(0, 1)
        npch = self._c_alpha.size
        w = (self._rng_c.standard_normal(npch) + 1j * self._rng_c.standard_normal(npch)) / np.sqrt(2.0)
        self._c_alpha = self._rho_c * self._c_alpha + np.sqrt(1.0 - self._rho_c ** 2) * w
        self.block += 1

    def _reflect(self, pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reflect positions at the edges of the annular sector, flipping the velocity component
        normal to the edge (radial at the arcs, angular at the straight edges)."""
        r = np.hypot(pos[:, 0], pos[:, 1])
        th = np.arctan2(pos[:, 1], pos[:, 0])
        e_r = np.stack([np.cos(th), np.sin(th)], 1)
        e_t = np.stack([-np.sin(th), np.cos(th)], 1)
        v_r, v_t = np.einsum("qi,qi->q", vel, e_r), np.einsum("qi,qi->q", vel, e_t)
        lo, hi, w = self.r_min, self.r_max, self.half_width
        for _ in range(2):                       # two passes handle a corner; steps are << the sector
            out_r = (r < lo) | (r > hi)
            r = np.where(r < lo, 2 * lo - r, np.where(r > hi, 2 * hi - r, r))
            v_r = np.where(out_r, -v_r, v_r)
            out_t = np.abs(th) > w
            th = np.where(th > w, 2 * w - th, np.where(th < -w, -2 * w - th, th))
            v_t = np.where(out_t, -v_t, v_t)
        r, th = np.clip(r, lo, hi), np.clip(th, -w, w)
        e_r = np.stack([np.cos(th), np.sin(th)], 1)
        e_t = np.stack([-np.sin(th), np.cos(th)], 1)
        # velocity re-expressed in the (possibly rotated) polar basis of the reflected position
        return r[:, None] * e_r, v_r[:, None] * e_r + v_t[:, None] * e_t

    # ------------------------------------------------------------------ checkpoints
    _ARRAYS = ("_pos", "_vel", "_heading", "_turn_rate", "_turn_left", "_amp_nominal_db", "_amp_db",
               "_glint_db", "_phase", "_phase_vel")

    def state_dict(self) -> dict[str, Any]:
        """All mutable state as torch tensors and Python scalars (complex alpha as a (N_c, 2) real view)."""
        state: dict[str, Any] = {"seed": self.seed, "n_targets": self.n_targets, "block": self.block,
                                 "rng": self._rng.bit_generator.state, "rng_clutter": self._rng_c.bit_generator.state}
        for name in self._ARRAYS:
            state[name.lstrip("_")] = torch.from_numpy(np.array(getattr(self, name)))
        state["clutter_alpha"] = torch.from_numpy(np.stack([self._c_alpha.real, self._c_alpha.imag], 1))
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the scene then continues bit for bit."""
        if int(state["n_targets"]) != self.n_targets or int(state["seed"]) != self.seed:
            raise ValueError(f"state of a scene with Q={state['n_targets']}, seed={state['seed']} "
                             f"does not fit Q={self.n_targets}, seed={self.seed}")
        self.block = int(state["block"])
        self._rng.bit_generator.state = state["rng"]
        self._rng_c.bit_generator.state = state["rng_clutter"]
        for name in self._ARRAYS:
            setattr(self, name, state[name.lstrip("_")].numpy().copy())
        a = state["clutter_alpha"].numpy()
        self._c_alpha = a[:, 0] + 1j * a[:, 1]


# ---------------------------------------------------------------------- the block simulator
@dataclass(frozen=True)
class Block:
    """One simulated block l: what was transmitted, what came back, and the truth."""

    block: int                      # l
    beams: np.ndarray               # codebook indices of the M_s beams, (M_s,)
    powers: np.ndarray              # P_m [W], (M_s,)
    vectors: np.ndarray             # v_m, (M_s, N_t)
    transmit: np.ndarray            # X_l, (N_t, N)
    echo: np.ndarray                # R_l, (N_r, N): targets + clutter + noise
    truth: TargetState              # the true state of block l
    target_echo: np.ndarray | None  # the target part of R_l alone (no clutter, no noise), if asked

    def observation(self, training: bool, *, with_truth: bool = False) -> Observation:
        """The :class:`~rfstudy.core.types.Observation` a tracker gets (the truth in training blocks
        only, or in every block with ``with_truth``: a reference such as ``genie_cv``)."""
        return Observation(block=self.block, echo=self.echo, transmit=self.transmit, beams=self.beams.copy(),
                           powers=self.powers.copy(), training=bool(training),
                           truth=self.truth if training or with_truth else None)


def simulate_block(scene: Scene, beams, powers, *, seed: int | None = None, block: int | None = None,
                   target_echo: bool = False) -> Block:
    """Simulate block l of ``scene`` under ``beams`` (codebook indices) with ``powers`` [W].

    1. probing symbols e_m[n] (``system.symbols``) from the stream ``[seed, 1, l]``;
    2. X_l = sum_m sqrt(P_m) v_m e_m[n] (Algorithm 1 line 5, :func:`rfstudy.sim.echo.transmit`);
    3. R_l = :meth:`Scene.echo` (eq:vector-echo-mono-dopp) with noise from ``[seed, 2, l]``.

    ``seed`` and ``block`` default to the scene's seed and current block (the common random
    numbers of :mod:`rfstudy.core.seeds`). The scene is not advanced. ``target_echo`` also returns
    the noiseless, clutter-free target part of the echo.
    """
    sy = scene.params.system
    seed = scene.seed if seed is None else int(seed)
    l = scene.block if block is None else int(block)
    beams = np.asarray(beams, dtype=int)
    powers = np.asarray(powers, dtype=float)
    rng_sym, rng_noise = seeds.block_generators(seed, l)
    V = scene.codebook[beams]                                                    # v_m, (M_s, N_t)
    X = _echo.transmit(V, powers, _echo.probing_symbols(beams.size, sy.n_slots, rng_sym, kind=sy.symbols))
    R = scene.echo(X, rng=rng_noise)
    Rt = scene.echo(X, rng=None, targets=True, clutter=False, noise=False) if target_echo else None
    return Block(block=l, beams=beams, powers=powers, vectors=V, transmit=X, echo=R, truth=scene.truth(),
                 target_echo=Rt)


class BlockWalk:
    """The walk over the blocks of one scene: the beams of block l (codebook indices, equal powers
    P_Tx / M_s) are set with :meth:`steer`, :meth:`next` simulates block l under them
    (:func:`simulate_block`: symbols ``[seed, 1, l]``, noise ``[seed, 2, l]``), moves the scene to
    block l+1 and returns block l with the true state of block l+1 (:meth:`simulate` and
    :meth:`advance` are its two halves, for a caller that reads the scene of block l in between,
    or skips a block's echo). What chooses the next beams
    (a tracker's prediction, the noisy truth, a fixed set) is the caller's.

    Parameters
    ----------
    params, n_targets, seed : those of the :class:`Scene` (its evolution never depends on the beams).
    beams : the beams of block 0 (default :func:`initial_beams`).
    """

    def __init__(self, params, n_targets: int | None = None, *, seed: int, beams=None):
        self.params = params
        self.scene = Scene(params, n_targets, seed=seed)
        self.steer(initial_beams(params) if beams is None else beams)

    @property
    def block(self) -> int:
        """l: the block :meth:`next` simulates."""
        return self.scene.block

    def steer(self, beams) -> None:
        """Probe the next block with ``beams`` (codebook indices) at equal powers."""
        self.beams = np.asarray(beams, dtype=int).copy()                 # v_{m,l}
        self.powers = _echo.equal_powers(self.params, self.beams.size)   # P_{m,l}

    def simulate(self, *, target_echo: bool = False) -> Block:
        """Block l under the current beams; the scene stays at block l (see :meth:`advance`)."""
        return simulate_block(self.scene, self.beams, self.powers, target_echo=target_echo)

    def advance(self) -> TargetState:
        """Move the scene to block l+1 and return its true state."""
        self.scene.advance()
        return self.scene.truth()

    def next(self, *, target_echo: bool = False) -> tuple[Block, TargetState]:
        """:meth:`simulate` then :meth:`advance`: ``(block l, truth of block l+1)``."""
        blk = self.simulate(target_echo=target_echo)
        return blk, self.advance()

    def state_dict(self) -> dict[str, Any]:
        return {"beams": [int(b) for b in self.beams], "powers": [float(x) for x in self.powers],
                "scene": self.scene.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.beams = np.asarray(state["beams"], dtype=int)
        self.powers = np.asarray(state["powers"], dtype=float)
        self.scene.load_state_dict(state["scene"])


# ---------------------------------------------------------------------- convenience
def scene_table(params, n_blocks: int, *, seed: int, n_targets: int | None = None) -> pd.DataFrame:
    """A tidy table of a scene over ``n_blocks`` blocks, one row per block x target.

    Columns: block, target, type, angle_deg, distance_m, radial_velocity_mps, doppler_hz,
    amplitude_db (20 log10 A), glint, phase_rad, gain_db (20 log10 |beta|, offset included).
    """
    scene = Scene(params, n_targets, seed=seed)
    rows = []
    for _ in range(int(n_blocks)):          # the scene's evolution is sequential in l
        ang, beta, dop = scene.target_scatterers()
        rows.append(dict(block=np.full(scene.n_targets, scene.block), target=np.arange(scene.n_targets),
                         type=scene.types, angle_deg=np.degrees(ang), distance_m=scene.distances,
                         radial_velocity_mps=scene.radial_velocity, doppler_hz=dop,
                         amplitude_db=scene.amplitude_db, glint=scene.glint, phase_rad=scene.phase,
                         gain_db=20.0 * np.log10(np.abs(beta))))
        scene.advance()
    return pd.concat([pd.DataFrame(r) for r in rows], ignore_index=True)


def simulate_fixed_beams(params, n_blocks: int, *, seed: int, n_targets: int | None = None,
                         beams="spread") -> dict[str, np.ndarray]:
    """Echoes of ``n_blocks`` blocks under one fixed beam set with equal powers P_Tx/M_s.

    ``beams``: ``"spread"`` | ``"random"`` (:func:`initial_beams`, the random one drawn from
    ``[seed, 3]``) or an explicit array of M_s codebook indices. Each block is
    :func:`simulate_block` (symbols ``[seed, 1, l]``, noise ``[seed, 2, l]``).

    Returns a dict: ``echoes`` (L, Nr, N) complex, ``transmit`` (L, Nt, N), ``angles`` (L, Q),
    ``distances`` (L, Q), ``types`` (Q,), ``beams`` (M_s,), ``powers`` (M_s,) [W].
    """
    sy = params.system
    if isinstance(beams, str):
        if beams not in INITIAL_BEAMS:
            raise ValueError(f"unknown beams {beams!r}; known: {INITIAL_BEAMS}")
        beams = initial_beams(params.with_overrides(**{"system.initial_beams": beams}),
                              seeds.random_beams_generator(seed))
    walk = BlockWalk(params, n_targets, seed=seed, beams=beams)
    q, L = walk.scene.n_targets, int(n_blocks)
    out = dict(echoes=np.empty((L, sy.n_rx, sy.n_slots), complex), transmit=np.empty((L, sy.n_tx, sy.n_slots), complex),
               angles=np.empty((L, q)), distances=np.empty((L, q)))
    for l in range(L):                      # sequential in l: block l+1 depends on block l
        b, _ = walk.next()
        out["echoes"][l], out["transmit"][l] = b.echo, b.transmit
        out["angles"][l], out["distances"][l] = b.truth.angles, b.truth.distances
    out.update(types=walk.scene.types.copy(), beams=walk.beams, powers=walk.powers)
    return out

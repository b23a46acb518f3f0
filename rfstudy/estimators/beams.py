"""Beam selection from predicted target states (Section III-C, eq:beam-score; Algorithm 1 lines 15-16).

Every tracker's prediction of block l+1 -- K samples of the Q angles and distances -- scores each
beam of the DFT codebook C_s by its path-loss-compensated array gain towards the predicted
targets, averaged over the K samples; the top-M_s beams are probed in block l+1 with equal power
P_Tx / M_s. All methods use this same rule (docs/decisions.md, decision 6).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rfstudy.core.types import Prediction
from rfstudy.sim.array import codebook, steering
from rfstudy.sim.echo import equal_powers  # P_{m,l+1} = P_Tx / M_s (Algorithm 1, line 16)

WEIGHTS = ("d4", "none")
POLICIES = ("predicted", "fixed", "random", "oracle")   # params.beams.policy (used by rfstudy.study.runner)
#: params.beams.score_over: what eq:beam-score averages over, the K predicted ``samples`` (paper)
#: or only their ``point`` estimate (Prediction.point(): the predictive distribution unused)
SCORE_OVER = ("samples", "point")


def random_beams(n_beams: int, codebook_size: int, rng: np.random.Generator) -> np.ndarray:
    """M_s distinct codebook indices drawn uniformly (the "random" policy of notebook 04), ascending."""
    return np.sort(rng.choice(int(codebook_size), size=int(n_beams), replace=False))


def path_loss_weight(distances, *, weight: str = "d4") -> np.ndarray:
    r"""The weight factor varrho_q of eq:beam-score.

    ``d4`` (the paper, Section IV): :math:`\varrho_q = \hat d_q^4`, compensating the round-trip
    amplitude attenuation :math:`\beta_q \propto 1/d_q^2`. ``none``: :math:`\varrho_q = 1`.
    """
    d = np.asarray(distances, dtype=float)
    if weight == "d4":
        return d ** 4
    if weight == "none":
        return np.ones_like(d)
    raise ValueError(f"unknown beam-score weight {weight!r}; known: {WEIGHTS}")


def beam_scores(angles, distances, codebook, *, weight: str = "d4") -> np.ndarray:
    r"""Score of every codebook beam, eq:beam-score averaged over the K predicted samples.

    .. math:: \mathrm{Score}(\mathbf v) = \frac1K \sum_{k=1}^K \sum_{q=1}^Q \varrho^{(k)}_q
              \left|\mathbf a_t(\hat\theta^{(k)}_q)^H \mathbf v\right|^2

    Vectorised over beams, targets and samples.

    Parameters
    ----------
    angles, distances : (K, Q) or (Q,) predicted angles [rad] and distances [m] of block l+1.
    codebook : (N_s, N_t) complex, row s is beam v_s (``rfstudy.sim.array.codebook``).
    weight : ``"d4"`` (varrho = d^4, the paper) or ``"none"``.

    Returns
    -------
    (N_s,) float scores.
    """
    angles = np.atleast_2d(np.asarray(angles, dtype=float))
    distances = np.atleast_2d(np.asarray(distances, dtype=float))
    if angles.shape != distances.shape:
        raise ValueError(f"angles {angles.shape} and distances {distances.shape} differ")
    codebook = np.asarray(codebook)
    a_t = steering(angles, codebook.shape[1])                  # a_t(theta_kq): (K, Q, Nt)
    gain = np.abs(a_t.conj() @ codebook.T) ** 2                # |a_t^H v_s|^2: (K, Q, N_s)
    rho = path_loss_weight(distances, weight=weight)           # varrho_kq: (K, Q)
    return np.einsum("kq,kqs->s", rho, gain) / angles.shape[0]  # sum over q, mean over k


TIE_RTOL = 1e-9   # scores closer than this fraction of the largest score are a tie


def top_beams(scores, n_beams: int) -> np.ndarray:
    """Indices of the ``n_beams`` highest scores, best first; scores that agree to ``TIE_RTOL`` of
    the largest are a tie, broken by the lower index, so that a tie that holds in real numbers is
    not broken by the last bit of a matrix product (and so by the CPU's BLAS kernel)."""
    scores = np.asarray(scores, dtype=float)
    if not 1 <= n_beams <= scores.shape[-1]:
        raise ValueError(f"cannot pick {n_beams} beams out of {scores.shape[-1]}")
    scale = float(np.max(np.abs(scores))) if scores.size else 0.0
    key = np.rint(scores / (scale * TIE_RTOL)) if np.isfinite(scale) and scale > 0 else scores
    return np.argsort(-key, kind="stable")[:n_beams]


@dataclass(frozen=True)
class BeamChoice:
    """The beams of the next block: codebook indices (M_s,), powers [W] (M_s,), scores (N_s,)."""

    beams: np.ndarray
    powers: np.ndarray
    scores: np.ndarray


class BeamSelector:
    r"""The selection rule shared by every method: eq:beam-score, top-M_s, equal power.

    Parameters
    ----------
    params : rfstudy.core.params.Params (system.codebook_size N_s, n_tx N_t, n_beams M_s, tx_power_dbm,
        beams.weight).
    weight : ``"d4"`` (paper) or ``"none"``; default ``params.beams.weight``.
    """

    def __init__(self, params, *, weight: str | None = None):
        weight = params.beams.weight if weight is None else weight
        path_loss_weight(np.ones(1), weight=weight)            # validates the option
        self.weight = weight
        self.score_over = params.beams.score_over
        if self.score_over not in SCORE_OVER:
            raise ValueError(f"unknown beams.score_over {self.score_over!r}; known: {SCORE_OVER}")
        self.n_beams = int(params.system.n_beams)
        self.params = params
        # C_s: the N_s DFT directions (study decision 1) steered with the N_t-element array
        self.codebook = codebook(int(params.system.codebook_size), int(params.system.n_tx))

    def scores(self, angles, distances) -> np.ndarray:
        """eq:beam-score of every codebook beam, averaged over the K samples."""
        return beam_scores(angles, distances, self.codebook, weight=self.weight)

    def select(self, angles, distances) -> BeamChoice:
        """The top-M_s beams for the predicted samples, with equal powers P_Tx/M_s."""
        s = self.scores(angles, distances)
        return BeamChoice(top_beams(s, self.n_beams), equal_powers(self.params, self.n_beams), s)

    def next_beams(self, policy: str, predicted, next_truth, *, fixed, rng) -> tuple[np.ndarray, np.ndarray]:
        """The beams of block l+1 under ``beams.policy`` (:data:`POLICIES`) and the eq:beam-score
        of the ``predicted`` samples (``.angles``, ``.distances``; with ``beams.score_over: point``
        of their point estimate only): ``predicted`` top-M_s on those scores (Algorithm 1 lines
        15-16), ``oracle`` the same rule on ``next_truth``, ``fixed`` the beams ``fixed``,
        ``random`` M_s distinct codebook beams from ``rng``."""
        if self.score_over == "point" and hasattr(predicted, "point"):
            point = predicted.point()
            predicted = Prediction(point.angles, point.distances)
        scores = self.scores(predicted.angles, predicted.distances)
        if policy == "predicted":
            return top_beams(scores, self.n_beams), scores
        if policy == "oracle":
            return self.select(next_truth.angles, next_truth.distances).beams, scores
        if policy == "fixed":
            return np.array(fixed, dtype=int), scores
        if policy == "random":
            return random_beams(self.n_beams, self.codebook.shape[0], rng), scores
        raise ValueError(f"unknown beam policy {policy!r}; known: {POLICIES}")

    def vectors(self, beams) -> np.ndarray:
        """The beam vectors v_m of codebook indices ``beams``: (M_s, N_t)."""
        return self.codebook[np.asarray(beams, dtype=int)]

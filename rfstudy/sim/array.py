"""Uniform linear arrays with lambda/2 spacing: steering vectors, DFT codebook, beampatterns."""
from __future__ import annotations

import numpy as np


def steering(theta, n: int) -> np.ndarray:
    r"""ULA steering vector(s) a(theta) of an ``n``-element lambda/2 array (Section II).

    .. math:: [\mathbf a(\theta)]_k = e^{j\pi k \sin\theta}/\sqrt{n},\quad k = 0..n-1

    Returns a complex array of shape ``theta.shape + (n,)``; used for both a_t and a_r.
    """
    return steering_u(np.sin(np.asarray(theta, dtype=float)), n)


def steering_u(u, n: int) -> np.ndarray:
    r"""The steering vector(s) of :func:`steering` at the electrical angle :math:`u = \sin\theta`
    (any shape -> ``u.shape + (n,)``), periodic in u with period 2 beyond |u| = 1: what a search
    in u (the angle-Doppler fit) steers with."""
    return np.exp(1j * np.pi * np.asarray(u, dtype=float)[..., None] * np.arange(n)) / np.sqrt(n)


def codebook_angles(n: int) -> np.ndarray:
    """Directions of the ``n`` DFT beams: sin(theta_k) = -1 + 2k/n, k = 0..n-1 (study decision 1)."""
    return np.arcsin(-1.0 + 2.0 * np.arange(n) / n)


def nearest_beam(theta, n_beams: int) -> np.ndarray:
    r"""Index of the DFT beam whose gain :math:`|\mathbf a_t(\theta)^H\mathbf v_k|^2` is largest
    for direction ``theta`` (any shape -> same shape, int): the beam nearest in :math:`\sin\theta`
    on the circle of period 2 (the array's phase :math:`\pi\sin\theta` wraps), since the gain is
    the array's Dirichlet kernel of :math:`\sin\theta-\sin\theta_k` and beams are 2/n apart.

    Computed from :math:`\sin\theta` alone rather than as an argmax over matrix products, so a
    target midway between two beams does not get its beam from a BLAS kernel's rounding; it equals
    that argmax away from exact ties, for codebooks of at least half as many beams as antennas.
    """
    u = (np.sin(np.asarray(theta, dtype=float)) + 1.0) * (n_beams / 2.0)   # position on the beam grid
    return np.rint(u).astype(int) % int(n_beams)


def dft_codebook(n: int) -> np.ndarray:
    """The ``n``-point DFT codebook C_s: complex ``(n, n)``, row k is beam k = a(theta_k).

    Rows are unit-norm and orthonormal (sin theta_k are spaced by 2/n, the array's null spacing).
    """
    return steering(codebook_angles(n), n)


def codebook(n_beams: int, n_antennas: int) -> np.ndarray:
    """The codebook C_s of ``n_beams`` DFT directions (sin theta_k = -1 + 2k/N_s) steered with an
    ``n_antennas``-element array: ``(N_s, N_t)``; equals :func:`dft_codebook` when N_s = N_t."""
    return steering(codebook_angles(n_beams), n_antennas)


def beampattern(weights, theta, n: int | None = None) -> np.ndarray:
    """Power gain |a(theta)^H w|^2 of beam(s) ``weights`` (..., n) on the angles ``theta`` (G,).

    Returns ``weights.shape[:-1] + theta.shape``.
    """
    weights = np.asarray(weights)
    n = weights.shape[-1] if n is None else n
    a = steering(theta, n)                       # (G, n)
    return np.abs(weights @ a.conj().T) ** 2     # a^H w for every beam and angle


def illumination(angles, V, powers, tx_power_w: float) -> np.ndarray:
    r"""Normalised transmit illumination :math:`\sum_m (P_m/P_{Tx})|\mathbf a_t(\theta)^H\mathbf v_m|^2`
    of every angle ``(...)`` under beam vectors ``V`` ``(M_s, N_t)`` at powers ``(M_s,)`` [W]:
    ``(...)`` (1 on a lit beam's peak at full power, about 0 off every beam)."""
    a_h = steering(angles, V.shape[1]).conj()
    return (np.abs(a_h @ V.T) ** 2) @ (np.asarray(powers, dtype=float) / tx_power_w)

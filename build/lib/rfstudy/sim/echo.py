"""The transmit matrix and the monostatic echo of eq:vector-echo-mono-dopp (Section II-A)."""
from __future__ import annotations

import numpy as np

from rfstudy.sim.array import steering

SYMBOLS = ("qpsk", "gaussian")      # system.symbols: the probing symbols e_m[n]


def probing_symbols(n_beams: int, n_slots: int, rng: np.random.Generator, kind: str = "qpsk") -> np.ndarray:
    """Normalised independent probing symbols e_m[n], shape ``(M, N)`` (study decision 2).

    ``qpsk``: unit modulus, (+-1 +-j)/sqrt(2). ``gaussian``: CN(0, 1).
    """
    if kind == "qpsk":
        bits = rng.integers(0, 2, size=(2, n_beams, n_slots))
        return ((2 * bits[0] - 1) + 1j * (2 * bits[1] - 1)) / np.sqrt(2.0)
    if kind == "gaussian":
        return (rng.standard_normal((n_beams, n_slots)) + 1j * rng.standard_normal((n_beams, n_slots))) / np.sqrt(2.0)
    raise ValueError(f"unknown probing symbols {kind!r}; known: {SYMBOLS}")


def transmit(beams, powers, symbols) -> np.ndarray:
    r"""The block's transmit matrix X = [s[1], ..., s[N]] (Section II-A).

    .. math:: \mathbf s[n] = \sum_m \sqrt{P_m}\,\mathbf v_m\, e_m[n]

    beams ``(M, Nt)``, powers ``(M,)`` in watts, symbols ``(M, N)`` -> ``(Nt, N)``.
    """
    beams = np.asarray(beams)
    powers = np.asarray(powers, dtype=float)
    if np.any(powers < 0):
        raise ValueError("beam powers must be non-negative")
    return beams.T @ (np.sqrt(powers)[:, None] * np.asarray(symbols))


def echo(X, angles, gains, dopplers, *, n_rx: int, slot_duration: float, noise_power: float,
         rng: np.random.Generator | None) -> np.ndarray:
    r"""The block's echo matrix R = [r[1], ..., r[N]] of eq:vector-echo-mono-dopp.

    .. math:: \mathbf r[n] = \sum_s \beta_s e^{j2\pi f'_s t_n} \mathbf a_r(\theta_s)
              \mathbf a_t(\theta_s)^H \mathbf s[n] + \mathbf z[n],\quad t_n = n T_s

    A pure function, vectorised over scatterers, antennas and slots (targets and clutter alike).

    Parameters
    ----------
    X : (Nt, N) complex transmit matrix.
    angles, gains, dopplers : (S,) scatterer angles [rad], complex coefficients, Doppler [Hz].
    n_rx : receive antennas N_r.
    slot_duration : T_s [s]; slot n (0-based) is at n * T_s.
    noise_power : sigma_r^2 [W] per receive antenna per slot; ``rng`` draws z ~ CN(0, sigma_r^2 I).
        With ``noise_power == 0`` no noise is drawn and ``rng`` may be None.
    """
    X = np.asarray(X)
    n_tx, n_slots = X.shape
    angles = np.atleast_1d(np.asarray(angles, dtype=float))
    gains = np.atleast_1d(np.asarray(gains, dtype=complex))
    dopplers = np.atleast_1d(np.asarray(dopplers, dtype=float))
    t = np.arange(n_slots) * slot_duration                          # t_n
    a_t = steering(angles, n_tx)                                    # (S, Nt)
    a_r = steering(angles, n_rx)                                    # (S, Nr)
    illumination = a_t.conj() @ X                                   # a_t(theta_s)^H s[n]: (S, N)
    phasor = np.exp(2j * np.pi * dopplers[:, None] * t[None, :])    # e^{j 2 pi f'_s t_n}: (S, N)
    R = a_r.T @ (gains[:, None] * phasor * illumination)            # sum over s: (Nr, N)
    if noise_power > 0:
        if rng is None:
            raise ValueError("echo with noise needs a generator rng")
        scale = np.sqrt(noise_power / 2.0)
        R = R + scale * (rng.standard_normal((n_rx, n_slots)) + 1j * rng.standard_normal((n_rx, n_slots)))
    return R


def equal_powers(params, n_beams: int | None = None) -> np.ndarray:
    """Equal beam powers P_m = P_Tx / M_s [W], shape ``(M_s,)``: meets sum_m P_m <= P_Tx with equality."""
    m = int(params.system.n_beams if n_beams is None else n_beams)
    return np.full(m, params.tx_power_w / m)


def angle_doppler_map(R, X, *, noise_power: float, slot_duration: float, n_angles: int = 181,
                      n_doppler: int | None = None, sector=np.pi / 2):
    r"""Monostatic matched filter of one block over angle and Doppler, normalised to the noise.

    .. math:: y(\theta, f) = \sum_n \mathbf a_r(\theta)^H \mathbf r[n]\;
              \overline{\mathbf a_t(\theta)^H \mathbf s[n]}\; e^{-j2\pi f t_n},\qquad
              \mathrm{SNR}(\theta, f) = \frac{|y|^2}{\sigma_r^2 \sum_n |\mathbf a_t(\theta)^H\mathbf s[n]|^2}

    For a lone target at (theta, f') it peaks at |beta|^2 sum_n |a_t^H s[n]|^2 / sigma_r^2, the
    coherent-integration SNR of :mod:`rfstudy.sim.linkbudget`. Dopplers alias into [-1/2T_s, 1/2T_s).

    Returns ``(theta (G,), f (F,), snr (G, F))`` with ``snr`` linear.
    """
    R, X = np.asarray(R), np.asarray(X)
    n_rx, n_slots = R.shape
    n_fft = int(n_doppler or 4 * n_slots)
    theta = np.linspace(-sector, sector, n_angles)
    y_r = steering(theta, n_rx).conj() @ R                            # a_r(theta)^H r[n]: (G, N)
    w = steering(theta, X.shape[0]).conj() @ X                        # a_t(theta)^H s[n]: (G, N)
    y = np.fft.fftshift(np.fft.fft(y_r * w.conj(), n=n_fft, axis=1), axes=1)   # sum_n ... e^{-j 2 pi f t_n}
    f = np.fft.fftshift(np.fft.fftfreq(n_fft, d=slot_duration))
    snr = np.abs(y) ** 2 / (noise_power * np.sum(np.abs(w) ** 2, axis=1, keepdims=True))
    return theta, f, snr

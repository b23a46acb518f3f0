r"""Classical direction finding and ranging: MUSIC, ESPRIT, least-squares amplitudes, distance.

Benchmarks (i) and (ii) of Section IV. Everything works on one block's echo matrix
:math:`\mathbf R_l = [\mathbf r_l[1], \dots, \mathbf r_l[N]] \in \mathbb C^{N_r\times N}` of
eq:vector-echo-mono-dopp. Angles are in radians, inside :math:`(-\pi/2, \pi/2)`.

The receive array is a :math:`\lambda/2` ULA, so the natural coordinate is the electrical angle
:math:`u = \sin\theta \in (-1, 1]`, in which :math:`\mathbf a_r` is periodic with period 2. Both
estimators work in :math:`u` and map back with :math:`\theta = \arcsin u`.

* :func:`music`: the MUSIC null spectrum :math:`D(u) = \mathbf a_r(u)^H \mathbf E_n\mathbf E_n^H
  \mathbf a_r(u)` is a trigonometric polynomial of degree :math:`N_r - 1` whose coefficients are
  the diagonal sums of the noise projector; it is evaluated on the whole grid with one FFT, its
  minima (pseudo-spectrum peaks) are picked on the grid and refined by Newton steps on the exact
  analytic derivatives, so the accuracy is not limited by the grid.
* :func:`esprit`: rotational invariance of the two :math:`N_r - 1` element subarrays, solved by
  total least squares (default) or least squares.
* :func:`angle_doppler` (beyond the paper): RELAX on the block's own model, angle and Doppler of
  each scatterer with the known transmit matrix, so targets the receive array cannot separate are
  separated by their Doppler (``method="relax"`` of :func:`estimate_targets`).
* :func:`ls_amplitudes` and :func:`distance_from_amplitude`: distance from the least-squares
  amplitude (docs/decisions.md, distance of the set estimators).
* :func:`aliased_range_rate` and :func:`unwrap_range_rate` (beyond the paper): the range rate a
  scatterer's Doppler says, known modulo :math:`\lambda/(2T_s)`, and made whole about a prediction
  (:func:`relax_targets` returns it with the angle-Doppler detections).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg

from rfstudy.sim.array import steering, steering_u
from rfstudy.core.types import TargetState

ESPRIT_METHODS = ("tls", "ls")     # doa.esprit: total or ordinary least squares
DOA_METHODS = ("music", "esprit", "relax")  # estimate_targets(method=...)
_U_EDGE = 1.0 - 1e-9          # keep arcsin(u) strictly inside (-pi/2, pi/2)


# Covariance and subspaces -----------------------------------------------------------------------
def sample_covariance(echo, *, forward_backward: bool = False) -> np.ndarray:
    r"""Sample covariance :math:`\hat{\mathbf R} = \tfrac1N \mathbf R_l \mathbf R_l^H` of the echo.

    With ``forward_backward`` the persymmetric average :math:`\tfrac12(\hat{\mathbf R} +
    \mathbf J\hat{\mathbf R}^*\mathbf J)` is returned (decorrelates coherent scatterers).
    """
    Y = np.asarray(echo)
    if Y.ndim != 2:
        raise ValueError(f"echo must be (N_r, N), got shape {Y.shape}")
    R = Y @ Y.conj().T / Y.shape[1]
    if forward_backward:
        R = 0.5 * (R + R[::-1, ::-1].conj())
    return R


def subspaces(R, n_sources: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signal subspace E_s ``(Nr, K)``, noise subspace E_n ``(Nr, Nr-K)`` and eigenvalues (descending)."""
    w, V = np.linalg.eigh(R)                    # ascending eigenvalues
    w, V = w[::-1], V[:, ::-1]
    return V[:, :n_sources], V[:, n_sources:], w


def _check_sources(echo, n_sources: int) -> int:
    n_rx = np.shape(echo)[0]
    if not (0 <= int(n_sources) < n_rx):
        raise ValueError(f"n_sources = {n_sources} must be in [0, N_r) = [0, {n_rx})")
    return int(n_sources)


def _u_limit(sector) -> float:
    """Largest |u| searched: sin(sector) if a sector half width [rad] is given, else the full field."""
    if sector is None:
        return _U_EDGE
    if not 0 < sector <= np.pi / 2:
        raise ValueError(f"sector half width {sector} must be in (0, pi/2]")
    return min(np.sin(sector), _U_EDGE)


# MUSIC ------------------------------------------------------------------------------------------
def _null_poly(En: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Coefficients of :math:`D(u) = \tfrac1{N_r}\sum_m c_m e^{j\pi m u}`, :math:`m = -(N_r-1)..N_r-1`.

    :math:`c_m = \sum_k [\mathbf E_n\mathbf E_n^H]_{k,k+m}` (diagonal sums of the noise projector).
    """
    n = En.shape[0]
    Pn = En @ En.conj().T
    k, l = np.indices((n, n))
    m = (l - k).ravel() + (n - 1)                                # offset of each entry's diagonal
    c = (np.bincount(m, Pn.real.ravel(), 2 * n - 1)
         + 1j * np.bincount(m, Pn.imag.ravel(), 2 * n - 1))
    return np.arange(-(n - 1), n), c


def _null_spectrum_grid(orders, c, n: int, grid: int) -> np.ndarray:
    """D(u_g) on u_g = -1 + 2g/G, g = 0..G-1, with one inverse FFT (exact for any G)."""
    h = np.zeros(grid, dtype=complex)
    # e^{j pi m u_g} = (-1)^m e^{j 2 pi m g / G}: fold the coefficients modulo G
    np.add.at(h, orders % grid, c * (-1.0) ** orders)
    return np.fft.ifft(h).real * grid / n


def _null_spectrum_at(orders, c, n: int, u, deriv: int = 0) -> np.ndarray:
    """D(u) or its first/second derivative in u at arbitrary points ``u`` (K,)."""
    phase = np.exp(1j * np.pi * np.outer(u, orders))              # (K, 2n-1)
    return (phase * (c * (1j * np.pi * orders) ** deriv)).sum(-1).real / n


def music_spectrum(echo, n_sources: int, *, grid: int = 2048, forward_backward: bool = False):
    r"""MUSIC pseudo-spectrum :math:`P(\theta) = 1/\|\mathbf E_n^H\mathbf a_r(\theta)\|^2` on a grid.

    Returns ``(theta, P)``: angles [rad] of the grid uniform in :math:`u = \sin\theta` over
    [-1, 1) (ascending) and the pseudo-spectrum there (linear scale, :math:`\ge 1`).
    """
    n_sources = _check_sources(echo, n_sources)
    _, En, _ = subspaces(sample_covariance(echo, forward_backward=forward_backward), n_sources)
    orders, c = _null_poly(En)
    D = _null_spectrum_grid(orders, c, En.shape[0], int(grid))
    u = -1.0 + 2.0 * np.arange(grid) / grid
    return np.arcsin(u), 1.0 / np.maximum(D, 1e-300)


def music(echo, n_sources: int, *, grid: int = 2048, refine_steps: int = 5, sector: float | None = None,
          forward_backward: bool = False) -> np.ndarray:
    r"""MUSIC angle estimates (Schmidt 1986): ``n_sources`` angles [rad], sorted ascending.

    .. math:: \hat\theta = \arg\max_\theta\, 1/\big(\mathbf a_r(\theta)^H\mathbf E_n
              \mathbf E_n^H\mathbf a_r(\theta)\big)

    1. :math:`\hat{\mathbf R} = \mathbf R_l\mathbf R_l^H/N`; its :math:`N_r - K` smallest
       eigenvectors span the noise subspace :math:`\mathbf E_n`.
    2. Null spectrum :math:`D(u)` on ``grid`` points uniform in :math:`u=\sin\theta` (one FFT).
    3. The K deepest local minima of D (circular in u) inside the searched field.
    4. ``refine_steps`` Newton steps :math:`u \leftarrow u - D'(u)/D''(u)` on the analytic
       derivatives, each step clamped to one grid spacing (so a refined peak stays its own).

    Parameters
    ----------
    echo : (N_r, N) complex echo matrix R_l.
    n_sources : K, with 0 <= K < N_r.
    grid : grid size G over u in [-1, 1).
    refine_steps : Newton steps after peak picking (0 = grid-limited).
    sector : half width [rad] of the searched field |theta| <= sector; None = (-pi/2, pi/2).
    forward_backward : forward-backward averaged covariance.

    Returns
    -------
    (K,) angles in (-pi/2, pi/2), ascending. When D has fewer than K local minima in the field
    (pure noise, small N_r) the remainder is filled deterministically with the grid points of
    largest pseudo-spectrum not yet chosen (then, if the grid is too coarse, evenly spaced angles),
    so exactly K finite angles always come back.
    """
    n_sources = _check_sources(echo, n_sources)
    if n_sources == 0:
        return np.zeros(0)
    grid = int(grid)
    if grid < 4:
        raise ValueError(f"MUSIC grid {grid} too small")
    u_max = _u_limit(sector)
    _, En, _ = subspaces(sample_covariance(echo, forward_backward=forward_backward), n_sources)
    n = En.shape[0]
    orders, c = _null_poly(En)
    D = _null_spectrum_grid(orders, c, n, grid)                   # step 2
    u = -1.0 + 2.0 * np.arange(grid) / grid
    inside = np.abs(u) <= u_max
    # step 3: circular local minima of D (peaks of P) inside the field, deepest first
    is_min = (D < np.roll(D, 1)) & (D <= np.roll(D, -1)) & inside
    cand = np.flatnonzero(is_min)
    cand = cand[np.argsort(D[cand], kind="stable")][:n_sources]
    picked = u[cand]
    if cand.size < n_sources:                                     # deterministic fill
        rest = np.flatnonzero(inside & ~np.isin(np.arange(grid), cand))
        rest = rest[np.argsort(D[rest], kind="stable")][: n_sources - cand.size]
        fill = u[rest]
        short = n_sources - cand.size - fill.size               # a grid too coarse for K points
        fill = np.concatenate([fill, np.linspace(-u_max, u_max, short + 2)[1:-1]])
    else:
        fill = np.zeros(0)
    # step 4: Newton refinement of the picked minima on the exact trigonometric polynomial
    du = 2.0 / grid
    for _ in range(int(refine_steps)):
        d1 = _null_spectrum_at(orders, c, n, picked, 1)
        d2 = _null_spectrum_at(orders, c, n, picked, 2)
        step = np.where(d2 > 0, -d1 / np.where(d2 > 0, d2, 1.0), 0.0)
        picked = picked + np.clip(step, -du, du)
    u_hat = np.clip(np.concatenate([picked, fill]), -u_max, u_max)
    return np.sort(np.arcsin(u_hat))


def music_whitened(echo, n_sources: int, whitening, *, grid: int = 2048, sector: float | None = None) -> np.ndarray:
    r"""MUSIC on a spatially whitened echo: ``n_sources`` angles [rad], ascending.

    ``echo`` is :math:`\mathbf W\mathbf R` for a whitening matrix :math:`\mathbf W` (N_r, N_r)
    (``whitening``); its sources lie along :math:`\mathbf W\mathbf a_r(\theta)`, so the null
    spectrum is :math:`D(\theta) = \|\mathbf E_n^H\mathbf W\mathbf a_r\|^2 / \|\mathbf W
    \mathbf a_r\|^2` (the whitened steering breaks the polynomial form of :func:`music`: it is
    evaluated on ``grid`` points uniform in sin(theta) and its minima refined by a parabola
    through the three grid points). Fewer minima than sources are filled as in :func:`music`."""
    n_sources = _check_sources(echo, n_sources)
    if n_sources == 0:
        return np.zeros(0)
    u_max = _u_limit(sector)
    _, En, _ = subspaces(sample_covariance(echo), n_sources)
    u = -1.0 + 2.0 * np.arange(int(grid)) / int(grid)
    inside = np.flatnonzero(np.abs(u) <= u_max)
    Wa = steering(np.arcsin(u[inside]), En.shape[0]) @ np.asarray(whitening).T      # (G, N_r): (W a)^T
    D = np.sum(np.abs(Wa.conj() @ En) ** 2, -1) / np.sum(np.abs(Wa) ** 2, -1)
    is_min = np.r_[False, (D[1:-1] < D[:-2]) & (D[1:-1] <= D[2:]), False]
    cand = np.flatnonzero(is_min)
    cand = cand[np.argsort(D[cand], kind="stable")][:n_sources]
    a, b, c = D[cand - 1], D[cand], D[cand + 1]
    denom = a - 2 * b + c
    shift = np.where(denom > 0, 0.5 * (a - c) / np.where(denom > 0, denom, 1.0), 0.0)
    picked = u[inside][cand] + np.clip(shift, -0.5, 0.5) * (2.0 / int(grid))
    if cand.size < n_sources:
        rest = np.setdiff1d(np.arange(inside.size), cand)
        rest = rest[np.argsort(D[rest], kind="stable")][: n_sources - cand.size]
        picked = np.concatenate([picked, u[inside][rest]])
    return np.sort(np.arcsin(np.clip(picked, -u_max, u_max)))


def clutter_whitening(echo, transmit, params) -> np.ndarray:
    r"""The whitening matrix :math:`(\hat{\mathbf R}_c + \sigma_r^2\mathbf I)^{-1/2}` of
    ``doa.clutter_suppression: whiten``: :math:`\hat{\mathbf R}_c = \hat{\mathbf C}\hat{\mathbf C}^H/N`
    the receive covariance of the block's clutter as the monostatic fit estimates it
    (:class:`MonostaticClutter` on ``doa.monostatic_terms`` slow terms, no rounds), the noise power
    of the link budget added."""
    fit = MonostaticClutter(transmit, echo.shape[0], slow_basis(echo.shape[1], params.doa.monostatic_terms))
    C = echo - fit.residual(echo)
    w, V = np.linalg.eigh(C @ C.conj().T / echo.shape[1] + params.noise_power_w * np.eye(echo.shape[0]))
    return (V / np.sqrt(w)) @ V.conj().T


# ESPRIT -----------------------------------------------------------------------------------------
def esprit(echo, n_sources: int, *, method: str = "tls", sector: float | None = None,
           forward_backward: bool = False) -> np.ndarray:
    r"""ESPRIT angle estimates (Roy & Kailath 1989): ``n_sources`` angles [rad], sorted ascending.

    With :math:`\mathbf E_1, \mathbf E_2` the first and last :math:`N_r-1` rows of the signal
    subspace, rotational invariance gives :math:`\mathbf E_1\boldsymbol\Psi \approx \mathbf E_2`
    and the eigenvalues of :math:`\boldsymbol\Psi` are :math:`e^{j\pi\sin\theta_q}`.

    ``method="tls"`` (default): total least squares, :math:`\boldsymbol\Psi = -\mathbf V_{12}
    \mathbf V_{22}^{-1}` from the right singular vectors of :math:`[\mathbf E_1\;\mathbf E_2]`;
    ``method="ls"``: :math:`\boldsymbol\Psi = \mathbf E_1^{+}\mathbf E_2`.
    ``sector`` (half width [rad]) clips the estimates into :math:`|\theta|\le` sector.
    Always returns K finite angles in (-pi/2, pi/2).
    """
    if method not in ESPRIT_METHODS:
        raise ValueError(f"unknown ESPRIT method {method!r}; known: {ESPRIT_METHODS}")
    n_sources = _check_sources(echo, n_sources)
    if n_sources == 0:
        return np.zeros(0)
    u_max = _u_limit(sector)
    Es, _, _ = subspaces(sample_covariance(echo, forward_backward=forward_backward), n_sources)
    E1, E2 = Es[:-1], Es[1:]                                      # two N_r - 1 subarrays
    K = n_sources
    if method == "ls":
        Psi = np.linalg.lstsq(E1, E2, rcond=None)[0]
    else:
        V = np.linalg.svd(np.hstack([E1, E2]))[2].conj().T        # (2K, 2K) right singular vectors
        V12, V22 = V[:K, K:], V[K:, K:]
        # Psi = -V12 V22^{-1}, i.e. Psi V22 = -V12 (lstsq tolerates a singular V22)
        Psi = -np.linalg.lstsq(V22.T, V12.T, rcond=None)[0].T
    phi = np.linalg.eigvals(Psi)                                  # e^{j pi sin(theta_q)}
    u_hat = np.angle(phi) / np.pi
    u_hat = np.where(np.isfinite(u_hat), u_hat, 0.0)
    return np.sort(np.arcsin(np.clip(u_hat, -u_max, u_max)))


# Angle and Doppler together (beyond the paper) -------------------------------------------------
class AngleDoppler(NamedTuple):
    angles: np.ndarray        # (K,) [rad], sorted ascending
    omega: np.ndarray         # (K,) Doppler phase per slot 2 pi f' T_s [rad], in [-pi, pi) (aliased)
    beta: np.ndarray          # (K,) complex amplitudes


def _columns(X, n_rx: int, u, omega) -> np.ndarray:
    """The unit-amplitude echoes a_r(u_k) c_k[n] e^{j omega_k n} of K scatterers, ``(K, N_r, N)``."""
    u, omega = np.atleast_1d(u), np.atleast_1d(omega)
    c = (steering_u(u, X.shape[0]).conj() @ X) * np.exp(1j * omega[:, None] * np.arange(X.shape[1]))
    return steering_u(u, n_rx)[:, :, None] * c[:, None, :]


class _Grid(NamedTuple):
    r"""A local search grid: P offsets in u by P in omega around each scatterer's estimate, held
    as the factors of the steering vectors and Doppler phases that do not depend on the centre,
    :math:`\mathbf a(u_0+\delta_i)^H = \mathbf a(u_0)^H \odot e^{-j\pi m\delta_i}\sqrt n` (likewise
    :math:`e^{-j(\omega_0+\epsilon_j)n} = e^{-j\omega_0 n}e^{-j\epsilon_j n}`), so a search costs
    no exponential per grid point."""
    du: np.ndarray            # (P,) offsets in u
    dw: np.ndarray            # (P,) offsets in omega [rad]
    rx: np.ndarray            # (P, N_r) a_r(du_i)^H
    tx: np.ndarray            # (P, N_t) a_t(du_i)^H
    slots: np.ndarray         # (N, P) e^{-j dw_j n}


def _grid(half_u: float, half_w: float, points: int, n_rx: int, n_tx: int, n_slots: int) -> _Grid:
    steps = np.linspace(-1.0, 1.0, points) if points > 1 else np.zeros(1)
    du, dw = half_u * steps, half_w * steps
    return _Grid(du, dw, steering_u(du, n_rx).conj(), steering_u(du, n_tx).conj(),
                 np.exp(-1j * np.arange(n_slots)[:, None] * dw))


def _energy(R, X, u0, w0, grid: _Grid):
    """For K residuals ``R`` ``(K, N_r, N)``, each on ``grid`` around its own centre ``(u0, w0)``
    ``(K,)``: the energy one scatterer there removes, :math:`|F|^2/e`, and its LS amplitude
    :math:`F/e`, two arrays ``(K, P_u, P_w)``."""
    n_tx, n_slots = X.shape
    n_rx = R.shape[1]
    k = len(u0)
    ar = grid.rx * np.exp(-1j * np.pi * u0[:, None, None] * np.arange(n_rx))      # (K, P, N_r): a_r(u0 + du_i)^H
    at = ar if n_tx == n_rx else grid.tx * np.exp(-1j * np.pi * u0[:, None, None] * np.arange(n_tx))
    c = (at.reshape(-1, n_tx) @ X).reshape(k, -1, n_slots)                   # (K, P, N) illumination
    g = ar @ R
    g *= c.conj()
    g *= np.exp(-1j * w0[:, None, None] * np.arange(n_slots))
    F = g @ grid.slots                                                       # (K, P_u, P_w)
    e = np.maximum(np.einsum("kpn,kpn->kp", c.real, c.real) + np.einsum("kpn,kpn->kp", c.imag, c.imag),
                   1e-300)[:, :, None]
    return (F.real ** 2 + F.imag ** 2) / e, F / e


def _vertex(fm, f0, fp) -> np.ndarray:
    """Offsets in grid steps of the vertices of the parabolas through three values around maxima."""
    den = fm - 2.0 * f0 + fp
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den < 0, np.clip(0.5 * (fm - fp) / den, -0.5, 0.5), 0.0)


def _refine(R, X, u, omega, grids):
    """The local maxima of the energy of one scatterer in each of K residuals ``R`` ``(K, N_r,
    N)`` around ``(u, omega)`` ``(K,)``: the argmax over each of ``grids`` in turn (coarse to fine,
    each around the last maximum; the last of ``grids`` is the single point at the centre), then a
    parabola per axis through the finest search grid's maximum, kept where it removes more.
    Returns ``(u, omega, beta)``, each ``(K,)``, u wrapped into [-1, 1)."""
    k = np.arange(R.shape[0])
    u0, w0 = np.asarray(u, float).copy(), np.asarray(omega, float).copy()
    *search, point = grids
    for grid in search:
        M, B = _energy(R, X, u0, w0, grid)
        p = len(grid.du)
        flat = M.reshape(len(k), -1).argmax(axis=1)
        i, j = flat // p, flat % p
        u0, w0, beta, best = u0 + grid.du[i], w0 + grid.dw[j], B[k, i, j], M[k, i, j]
    hu, hw = grid.du[1] - grid.du[0], grid.dw[1] - grid.dw[0]
    im, ip, jm, jp = np.clip(i - 1, 0, p - 1), np.clip(i + 1, 0, p - 1), np.clip(j - 1, 0, p - 1), np.clip(j + 1, 0, p - 1)
    ou = np.where((i > 0) & (i < p - 1), _vertex(M[k, im, j], best, M[k, ip, j]), 0.0)
    ow = np.where((j > 0) & (j < p - 1), _vertex(M[k, i, jm], best, M[k, i, jp]), 0.0)
    u1, w1 = u0 + ou * hu, w0 + ow * hw
    M1, B1 = _energy(R, X, u1, w1, point)
    better = M1[:, 0, 0] >= best
    u0, w0, beta = np.where(better, u1, u0), np.where(better, w1, w0), np.where(better, B1[:, 0, 0], beta)
    return np.mod(u0 + 1.0, 2.0) - 1.0, np.angle(np.exp(1j * w0)), beta


def angle_doppler(echo, transmit, n_sources: int, *, sector: float | None = None, oversample: int = 4,
                  sweeps: int = 2) -> AngleDoppler:
    r"""Angles, Dopplers and amplitudes of ``n_sources`` scatterers by RELAX (Li & Stoica 1996) on
    the block's own model, eq:vector-echo-mono-dopp:

    .. math:: \mathbf r[n] = \sum_q \beta_q e^{j\omega_q n}\,\mathbf a_r(\theta_q)\,c_q[n]
              + \mathbf z[n],\qquad c_q[n] = \mathbf a_t(\theta_q)^H\mathbf s[n]

    with the transmit matrix known and the Doppler phase per slot :math:`\omega_q = 2\pi f'_q T_s`
    constant over the block (aliased: only its value modulo 2 pi is seen). ESPRIT and MUSIC use the
    receive covariance alone, so two targets closer than the receive array resolves are one to
    them; here they also differ by their Doppler (the block's N slots resolve 1/(N T_s)) and by the
    transmit illumination. For one scatterer at (theta, omega) the least-squares amplitude is
    :math:`\hat\beta = F/e` and the energy it removes :math:`|F|^2/e`, with
    :math:`F = \sum_n \overline{c_\theta[n]}\,e^{-j\omega n}\,\mathbf a_r(\theta)^H\mathbf r[n]`
    (one FFT over n per angle) and :math:`e = \sum_n |c_\theta[n]|^2`.

    RELAX adds the scatterers one at a time: the new one at the maximum of the energy map of the
    residual (a grid ``oversample`` times finer than the receive beamwidth in sin theta and than
    1/N in Doppler), then refined locally (a 7 x 7 grid over one map cell either side, another over
    a third of it, a parabola per axis), after which every scatterer found so far is re-fitted
    on the echo minus all the others (all at once, each on the others' last fit), ``sweeps`` times,
    and once more one after the other at the end. ``sector`` (half width [rad]) bounds the search.
    Returns :class:`AngleDoppler` sorted by angle.
    """
    R = np.asarray(echo)
    X = np.asarray(transmit)
    n_sources = _check_sources(R, n_sources)
    if n_sources == 0:
        return AngleDoppler(np.zeros(0), np.zeros(0), np.zeros(0, complex))
    n_rx, n_slots = R.shape
    n_tx = X.shape[0]
    u_max = _u_limit(sector)
    du = 2.0 / (n_rx * oversample)
    us = np.arange(-np.floor(u_max / du), np.floor(u_max / du) + 1) * du
    Ar = steering_u(us, n_rx).conj()                                                 # (G, N_r)
    C = steering_u(us, n_tx).conj() @ X                                              # (G, N)
    e = np.maximum(np.sum(np.abs(C) ** 2, axis=1), 1e-300)                       # (G,)
    n_fft = n_slots * oversample
    dw = 2 * np.pi / n_fft
    grids = (_grid(du, dw, 7, n_rx, n_tx, n_slots), _grid(du / 3, dw / 3, 7, n_rx, n_tx, n_slots),
             _grid(0.0, 0.0, 1, n_rx, n_tx, n_slots))
    u = np.zeros(0)
    om = np.zeros(0)
    b = np.zeros(0, complex)
    comps = np.zeros((0, n_rx, n_slots), complex)                                # b_k times scatterer k's echo
    resid = R.copy()                                                             # R minus every component
    for q in range(n_sources):
        F = np.fft.fft((Ar @ resid) * C.conj(), n=n_fft, axis=1)                 # (G, n_fft), omega_k = 2 pi k / n_fft
        g, k = np.unravel_index(int(np.argmax((F.real ** 2 + F.imag ** 2) / e[:, None])), F.shape)
        u1, o1, b1 = _refine(resid[None], X, us[g:g + 1], np.array([2 * np.pi * k / n_fft]), grids)
        c1 = b1[:, None, None] * _columns(X, n_rx, u1, o1)
        u, om, b, comps = np.append(u, u1), np.append(om, o1), np.append(b, b1), np.concatenate([comps, c1])
        resid = resid - c1[0]
        for _ in range(int(sweeps) if q else 0):                                 # RELAX: re-fit all on the rest
            u, om, b = _refine(resid[None] + comps, X, u, om, grids)
            comps = b[:, None, None] * _columns(X, n_rx, u, om)
            resid = R - comps.sum(axis=0)
    for j in range(n_sources if n_sources > 1 else 0):                           # one cyclic sweep
        rest = resid + comps[j]
        u1, o1, b1 = _refine(rest[None], X, u[j:j + 1], om[j:j + 1], grids)
        u[j], om[j], b[j] = u1[0], o1[0], b1[0]
        comps[j] = b1[0] * _columns(X, n_rx, u1, o1)[0]
        resid = rest - comps[j]
    order = np.argsort(u)
    th = np.arcsin(np.clip(u[order], -u_max, u_max))
    return AngleDoppler(th, np.angle(np.exp(1j * om[order])), b[order].astype(complex))


# Least-squares amplitudes and distance (study decision 7) ---------------------------------------
class Amplitudes(NamedTuple):
    per_slot: np.ndarray      # b_q[n] = beta_q e^{j 2 pi f'_q t_n}, (K, N) complex (nan where unilluminated)
    magnitude: np.ndarray     # |beta_q| estimate, (K,)


def ls_amplitudes(echo, transmit, angles, *, noise_power: float = 0.0) -> Amplitudes:
    r"""Least-squares complex amplitudes of scatterers at known ``angles`` (study decision 7).

    The echo model eq:vector-echo-mono-dopp at slot n reads
    :math:`\mathbf r[n] = \mathbf A_r\,\mathrm{diag}(\mathbf c[n])\,\mathbf b[n] + \mathbf z[n]`
    with :math:`\mathbf A_r = [\mathbf a_r(\theta_q)]_q`, the illumination
    :math:`c_q[n] = \mathbf a_t(\theta_q)^H\mathbf s[n]` (known transmit matrix) and
    :math:`b_q[n] = \beta_q e^{j2\pi f'_q t_n}`. The Doppler is unknown and aliased at
    :math:`T_s` = 1 ms (a car's :math:`2v/\lambda` is about 2.8 kHz), so b is solved per slot, for
    all slots at once: :math:`\mathbf y = \mathbf A_r^{+}\mathbf R`, :math:`b_q[n] = y_q[n]/c_q[n]`.
    Its modulus is constant over slots; :math:`|\beta_q|` is their RMS weighted by the illumination
    power (the least-squares fit of :math:`|y_q[n]|^2 \approx |\beta_q|^2|c_q[n]|^2`), debiased by
    the known noise: :math:`|\hat\beta_q|^2 = \max(0, \sum_n |y_q[n]|^2 - N\sigma_r^2
    [(\mathbf A_r^H\mathbf A_r)^{-1}]_{qq}) / \sum_n |c_q[n]|^2`. The weighting keeps slots where
    a target is barely illuminated from dominating.

    Parameters
    ----------
    echo : (N_r, N) echo; transmit : (N_t, N) transmit matrix X; angles : (K,) [rad].
    noise_power : sigma_r^2 [W] for the debiasing (0 = none).
    """
    R = np.asarray(echo)
    X = np.asarray(transmit)
    angles = np.atleast_1d(np.asarray(angles, dtype=float))
    n_rx, n_slots = R.shape
    Ar = steering(angles, n_rx).T                                 # (Nr, K)
    c = steering(angles, X.shape[0]).conj() @ X                   # a_t(theta_q)^H s[n]: (K, N)
    Ar_pinv = np.linalg.pinv(Ar, rcond=1e-10)
    y = Ar_pinv @ R                                               # per-slot LS, all slots at once
    with np.errstate(divide="ignore", invalid="ignore"):
        b = np.where(np.abs(c) > 0, y / c, np.nan)
    noise_gain = np.sum(np.abs(Ar_pinv) ** 2, axis=1)             # [(A^H A)^{-1}]_qq = ||row q of A^+||^2
    num = np.maximum(np.sum(np.abs(y) ** 2, axis=1) - n_slots * noise_power * noise_gain, 0.0)
    den = np.sum(np.abs(c) ** 2, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = np.where(den > 0, np.sqrt(num / den), 0.0)
    return Amplitudes(b, mag)


def distance_from_amplitude(magnitude, *, wavelength: float, r_min: float, r_max: float,
                            offset_db: float = 0.0) -> np.ndarray:
    r"""Distance from :math:`|\beta| = (\lambda/4\pi d)^2\,10^{\mathrm{offset}/20}` (decision 7).

    Inverts the two-way free-space attenuation :math:`g = (\lambda/4\pi d)^2` under unit mean
    reflectivity power :math:`\mathbb E|\tilde\beta|^2 = 1`, i.e. :math:`|\tilde\beta| = 1`,
    including the study's reflectivity offset (``system.reflectivity_offset_db``):
    :math:`d = \tfrac{\lambda}{4\pi}\sqrt{10^{\mathrm{offset}/20}/|\beta|}`, clipped to
    [r_min, r_max] (a zero amplitude maps to r_max).
    """
    mag = np.asarray(magnitude, dtype=float)
    with np.errstate(divide="ignore"):
        d = wavelength / (4 * np.pi) * np.sqrt(10.0 ** (offset_db / 20.0) / mag)
    return np.clip(np.where(np.isnan(d), r_max, d), r_min, r_max)


def reflectivity_level_db(true_distance, amplitude_distance) -> np.ndarray:
    r"""A target's reflectivity level [dB] as a block with known truth measures it:
    :math:`40\log_{10}(d/\hat d)`, since :func:`distance_from_amplitude` with
    :math:`|\tilde\beta| = 10^{a/20}` returns :math:`\hat d = d\,10^{-a/40}` (NaN where either is
    not positive)."""
    d, dh = np.asarray(true_distance, dtype=float), np.asarray(amplitude_distance, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        level = 40.0 * np.log10(d / dh)
    return np.where(np.isfinite(level), level, np.nan)


def level_of_blocks(levels) -> np.ndarray:
    """Each target's level [dB] from the levels of several blocks ``(n, Q)`` (NaN where a block
    measured none): their median, robust to glints and to a neighbour's detection; 0 dB (the unit
    reflectivity of decision 7) for a target with none."""
    levels = np.asarray(levels, dtype=float)
    has = ~np.isnan(levels).all(axis=0)
    return np.where(has, np.nanmedian(np.where(has[None], levels, 0.0), axis=0), 0.0)


def calibrated_distance(amplitude_distance, level_db, *, r_min: float, r_max: float) -> np.ndarray:
    r""":func:`distance_from_amplitude`'s distance with the target's level ``level_db`` instead of
    the unit reflectivity: :math:`\hat d\,10^{a/40}`, clipped to [r_min, r_max]."""
    return np.clip(np.asarray(amplitude_distance, dtype=float) * 10.0 ** (np.asarray(level_db, dtype=float) / 40.0),
                   r_min, r_max)


def aliased_range_rate(omega, *, wavelength: float, slot_duration_s: float) -> np.ndarray:
    r"""The range rate [m/s] a Doppler phase per slot :math:`\omega = 2\pi f' T_s` (rad, in
    :math:`[-\pi, \pi)`) says, with the scene's :math:`f' = 2\dot d/\lambda`:
    :math:`\dot d = \omega\lambda/(4\pi T_s)`. Aliased: it is known only modulo
    :math:`\lambda/(2T_s)` (5.35 m/s at 28 GHz and 1 ms slots; :func:`unwrap_range_rate`)."""
    return np.asarray(omega, dtype=float) * wavelength / (4 * np.pi * slot_duration_s)


def unwrap_range_rate(aliased, reference, span: float) -> np.ndarray:
    """The range rate ``aliased + k span`` (k integer) nearest ``reference``: an aliased Doppler
    measurement made whole by a prediction that is within ``span``/2 of the truth."""
    aliased, reference = np.asarray(aliased, dtype=float), np.asarray(reference, dtype=float)
    return aliased + span * np.round((reference - aliased) / span)


# What the trackers call -------------------------------------------------------------------------
CLUTTER_SUPPRESSIONS = ("none", "cancel", "monostatic", "whiten")   # doa.clutter_suppression


def cancel_static(echo, transmit, doppler_bins: int = 3) -> np.ndarray:
    r"""The echo minus its least-squares fit on the known probing near zero Doppler: the regressors
    are the rows of X modulated by :math:`e^{j2\pi k n/N}` for :math:`|k| \le K` (``doppler_bins``;
    bins of :math:`1/(N T_s)`), so the clutter patches (static, or slowly varying within the block)
    are removed, while a target whose Doppler is several bins away keeps its echo, less the
    fraction its random symbols share with the regressors (about :math:`(2K+1) M_s / N`).
    ``echo`` (N_r, N), ``transmit`` X (N_t, N) -> (N_r, N)."""
    Y, X = np.asarray(echo), np.asarray(transmit)
    n = X.shape[1]
    k = np.arange(-int(doppler_bins), int(doppler_bins) + 1)
    regressors = (X[None, :, :] * np.exp(2j * np.pi * np.outer(k, np.arange(n)) / n)[:, None, :]).reshape(-1, n)
    _, sv, Wh = np.linalg.svd(regressors, full_matrices=False)
    W = Wh[sv > sv[0] * 1e-10].conj().T                 # (N, r): the regressors' row space
    return Y - (Y @ W) @ W.conj().T


def slow_basis(n_slots: int, terms: int) -> np.ndarray:
    r"""The slow variation of a block: the orthonormal polynomials of degree 0 .. ``terms`` - 1 in
    the slot index (the discrete Gram polynomials, the limit of the prolate spheroidal sequences
    as their bandwidth goes to zero), rows (terms, N). A clutter patch's Doppler of a few Hz turns
    its phase by a fraction of a cycle in a block (5 Hz: 0.32 cycles in 64 ms), which a few terms
    capture to a tiny residual, where as many DFT bins leave its leakage (a 0.3-bin tone loses only
    15-17 dB to 3-7 bins)."""
    t = np.linspace(-1.0, 1.0, int(n_slots))
    q, _ = np.linalg.qr(np.vander(t, int(terms), increasing=True))
    return q.T * np.sign(q[-1])[:, None]                              # (terms, N), orthonormal rows


class MonostaticClutter:
    r"""The least-squares fit of a *monostatic* channel that varies slowly in the block, for one
    transmit matrix X (N_t, N), ``n_rx`` receive antennas and the slow ``basis`` (K, N).

    A scatterer seen by the co-located arrays adds :math:`\gamma\,\mathbf a_r(\theta)\mathbf
    a_t(\theta)^H\mathbf X`, and :math:`[\mathbf a_r(\theta)\mathbf a_t(\theta)^H]_{ij} =
    e^{j\pi(i-j)\sin\theta}/\sqrt{N_rN_t}` depends on :math:`i - j` only: every sum of such
    terms, the clutter's channel whatever its patches, is a Toeplitz matrix, :math:`N_r + N_t - 1`
    complex numbers instead of the :math:`N_r N_t` of any channel (:func:`cancel_static`). So the
    regressors are :math:`\mathbf E_m\mathbf X \odot \mathbf h_k` for the :math:`N_r + N_t - 1`
    diagonals :math:`\mathbf E_m` and the rows :math:`\mathbf h_k` of ``basis``, the slow
    variation within the block (:func:`slow_basis`): :math:`K(N_r + N_t - 1)` of the :math:`N_r N`
    dimensions of the echo (189 of 2048 for K = 3 on the paper's array), so a target whose Doppler
    is tens of Hz or more keeps about 90-97 % of its power, where :func:`cancel_static` with 7 bins
    keeps :math:`1 - 7M_s/N` = 12 %.

    The normal equations are formed from the structure (the Gram matrix from the
    :math:`N_t \times N_t` products :math:`\mathbf X\,\mathrm{diag}(\bar{\mathbf h}_k \odot
    \mathbf h_{l})\mathbf X^H` and prefix sums along their diagonals, the right-hand side from
    :math:`\mathbf R\,\mathrm{diag}(\bar{\mathbf h}_k)\mathbf X^H`), never from the
    :math:`N_r N \times K(N_r+N_t-1)` regressor matrix, and solved by Cholesky with a ridge
    of 1e-10 of the largest diagonal (the Gram matrix is singular under M_s DFT beams). :meth:`residual` is the echo minus its fit.
    """

    def __init__(self, transmit, n_rx: int, basis):
        X, H = np.asarray(transmit), np.atleast_2d(np.asarray(basis))
        self.H, self.n_rx = H, int(n_rx)
        nr, nt, nk = self.n_rx, X.shape[0], H.shape[0]
        m = np.arange(-(nt - 1), nr)                                  # the diagonals m = i - j
        self.m = m
        # Gram: <E_m X h_k, E_m' X h_l> = sum_i W_kl[i - m', i - m] over the rows i where both
        # diagonals exist, W_kl = X diag(conj(h_k) h_l) X^H: a contiguous stretch of W_kl's diagonal
        # m - m', summed from prefix sums along its diagonals
        self._Xh = X.conj().T
        W = (X * (H.conj()[:, None, :] * H[None, :, :])[:, :, None, :]) @ self._Xh   # (k, l, N_t, N_t)
        a = np.arange(nt)
        b = a[None, :] - np.arange(-(nt - 1), nt)[:, None]            # b = a - delta of W[a, b]
        diag = np.where((b >= 0) & (b < nt), W[..., a[None, :], np.clip(b, 0, nt - 1)], 0)   # (k, l, a - b, a)
        prefix = np.concatenate([np.zeros(diag.shape[:-1] + (1,), diag.dtype), np.cumsum(diag, -1)], -1)
        mm, mp = m[:, None], m[None, :]
        lo = np.maximum(0, np.maximum(mm, mp))                        # the rows i both have
        hi = np.minimum(nr - 1, np.minimum(mm, mp) + nt - 1)
        d = np.clip(mm - mp + nt - 1, 0, 2 * nt - 2)
        start, stop = np.clip(lo - mp, 0, nt), np.clip(hi - mp + 1, 0, nt)
        T = np.where((hi >= lo) & (np.abs(mm - mp) < nt), prefix[..., d, stop] - prefix[..., d, start], 0)
        self.gram = T.transpose(2, 0, 3, 1).reshape(m.size * nk, -1)  # rows (m, k), columns (m', l)
        J = np.arange(nr)[None, :] - m[:, None]                       # (m, i) -> the transmit row j = i - m
        self._valid, self._J = (J >= 0) & (J < nt), np.clip(J, 0, nt - 1)
        self._rows = np.arange(nr)[None, :]
        self._diagonal_of = np.arange(nr)[:, None] - np.arange(nt)[None, :] + nt - 1   # (i, j) -> index of m = i - j
        self._XH = (X[:, None, :] * H[None, :, :]).reshape(nt * nk, X.shape[1])        # the rows of X h_k, (N_t K, N)
        self._solve = _psd_solver(self.gram)

    def project(self, echo) -> np.ndarray:
        """<E_m X h_k, R> for every regressor, rows (m, k): sum_i V_k[i, i - m], V_k = R diag(conj(h_k)) X^H."""
        V = (np.asarray(echo) * self.H.conj()[:, None, :]) @ self._Xh  # (k, N_r, N_t)
        return np.where(self._valid[None], V[:, self._rows, self._J], 0).sum(-1).T.reshape(-1)

    def project_outer(self, p, u) -> np.ndarray:
        """:meth:`project` of the rank-one echoes p_c u_c^T, rows (C, K(N_r + N_t - 1)), for p (C, N_r)
        and u (C, N): <E_m X h_k, p u^T> = sum_i p_i w_k[i - m] with w_k = conj(X) (conj(h_k) u),
        never forming the C echoes (what the bound of :func:`rfstudy.estimators.bounds.fitted_clutter_crb`
        needs for its target columns)."""
        p, u = np.atleast_2d(p), np.atleast_2d(u)
        w = (self.H.conj()[None] * u[:, None, :]) @ self._Xh              # (C, K, N_t)
        g = np.where(self._valid[None, None], w[:, :, self._J], 0)         # (C, K, m, N_r): w_k[i - m]
        return (g @ p[:, None, :, None])[..., 0].transpose(0, 2, 1).reshape(p.shape[0], -1)

    def synthesize(self, coefficients) -> np.ndarray:
        """sum c_mk E_m X h_k: the channel's echo (N_r, N)."""
        c = np.asarray(coefficients).reshape(self.m.size, self.H.shape[0])
        toeplitz = c[self._diagonal_of]                               # (N_r, N_t, K)
        return toeplitz.reshape(self.n_rx, -1) @ self._XH

    def solve(self, rhs) -> np.ndarray:
        """(M^H M)^+ rhs for a vector or columns of projections (the normal equations' solver)."""
        return self._solve(rhs)

    def residual(self, echo) -> np.ndarray:
        """The echo minus its least-squares fit by the channel."""
        return np.asarray(echo) - self.synthesize(self._solve(self.project(echo)))


def cancel_monostatic(echo, transmit, basis) -> np.ndarray:
    """The echo minus its least-squares fit by a monostatic channel on the slow ``basis``
    (:class:`MonostaticClutter`). ``echo`` (N_r, N), ``transmit`` X (N_t, N) -> (N_r, N)."""
    return MonostaticClutter(transmit, np.asarray(echo).shape[0], basis).residual(echo)


def _psd_solver(G, ridge: float = 1e-10):
    """x -> G^{-1} x for a Hermitian positive semi-definite G (vectors or matrices of columns), by
    Cholesky of G + ``ridge`` max(diag G) I: directions of G far below the ridge (the regressors
    that are combinations of others: the Gram matrix of the monostatic fit under M_s DFT beams is
    singular) give nothing, as in a pseudo-inverse, at a tenth of an eigendecomposition's cost."""
    G = np.asarray(G)
    factor = scipy.linalg.cho_factor(G + ridge * np.abs(np.diag(G)).max() * np.eye(G.shape[0]), check_finite=False)
    return lambda x: scipy.linalg.cho_solve(factor, x, check_finite=False)


def separate_clutter(echo, transmit, estimate, params):
    r"""The angles of one block and the echo they were estimated on, under ``doa.clutter_suppression``.

    ``estimate`` maps an echo to angles (MUSIC or ESPRIT with the study's settings). ``none``: the
    echo itself. ``cancel``: :func:`cancel_static` of the echo (K = ``doa.cancel_doppler_bins``).
    ``monostatic``: the echo split into a slowly varying Toeplitz channel (:func:`cancel_monostatic`
    on the :func:`slow_basis` of ``doa.monostatic_terms`` terms: the clutter, and any target with
    a Doppler of a few Hz) and targets at the estimated angles, by alternating least squares
    (``doa.monostatic_iterations`` rounds): the targets' echo (each a free time signal at its angle,
    :math:`\mathbf A_r(\hat\theta)\mathbf A_r(\hat\theta)^+(\mathbf R - \hat{\mathbf C})`) is
    taken out before the clutter is fitted again, so the clutter fit no longer takes the few per cent
    of a strong target's echo that it shares with the regressors, whose smear masks weak targets
    (ESPRIT within 2 deg of a target, quick, +100 dB, the paper's clutter, 25 blocks: 78 % without
    the rounds, 85 % after 6 at 3 terms, 81 % -> 92 % after 3 at 5 terms; 98 % with the clutter
    known and subtracted exactly). Starting from the clutter fit, a static
    scatterer at a target's angle stays in the clutter. Returns ``(angles, echo)`` with ``echo``
    the echo minus the clutter fit (the echo itself for ``none``)."""
    mode = params.doa.clutter_suppression
    if mode == "none":
        return estimate(echo), echo
    if mode == "cancel":
        y = cancel_static(echo, transmit, params.doa.cancel_doppler_bins)
        return estimate(y), y
    if mode == "whiten":
        raise ValueError("doa.clutter_suppression 'whiten' changes the steering vectors: its angles come "
                         "from estimate_targets with MUSIC (music_whitened), not from another estimator")
    if mode != "monostatic":
        raise ValueError(f"unknown doa.clutter_suppression {mode!r}; known: {CLUTTER_SUPPRESSIONS}")
    clutter = MonostaticClutter(transmit, echo.shape[0], slow_basis(echo.shape[1], params.doa.monostatic_terms))
    y = clutter.residual(echo)                                         # R - C
    angles = estimate(y)
    for _ in range(int(params.doa.monostatic_iterations)):
        A = steering(angles, echo.shape[0]).T                         # (N_r, Q)
        targets = A @ np.linalg.lstsq(A, y, rcond=None)[0]
        y = targets + clutter.residual(echo - targets)                 # R - C(R - targets)
        angles = estimate(y)
    return angles, y


def relax_targets(echo, transmit, n_sources: int, params, *, clip: bool = True) -> tuple[TargetState, np.ndarray]:
    """The angles and amplitude distances of :func:`angle_doppler` on one block (on the echo
    without its clutter fit under ``doa.clutter_suppression`` cancel or monostatic; distances as
    :func:`estimate_targets` gives them) and each scatterer's aliased range rate [m/s]
    (:func:`aliased_range_rate` of its Doppler), both sorted by angle."""
    if params.doa.clutter_suppression == "whiten":
        raise ValueError("doa.clutter_suppression 'whiten' works with MUSIC only, not 'relax': "
                         "whitening breaks the echo's model that the angle-Doppler fit uses")
    sector = params.sector_half_width if params.doa.restrict_to_sector else None
    r_lo, r_hi = (params.system.r_min_m, params.system.r_cell_m) if clip else (0.0, np.inf)
    fit: dict = {}

    def relax(y):
        fit["ad"] = angle_doppler(y, transmit, n_sources, sector=sector)
        return fit["ad"].angles
    angles, _ = separate_clutter(echo, transmit, relax, params)
    d = distance_from_amplitude(np.abs(fit["ad"].beta), wavelength=params.wavelength, r_min=r_lo, r_max=r_hi,
                                offset_db=params.system.reflectivity_offset_db)
    rate = aliased_range_rate(fit["ad"].omega, wavelength=params.wavelength,
                              slot_duration_s=params.system.slot_duration_s)
    return TargetState(angles, d), rate


def estimate_targets(echo, transmit, n_sources: int, params, *, method: str = "music", clip: bool = True):
    """Angles (MUSIC or ESPRIT) and LS distances of one block with the study's settings, or
    (``method="relax"``) the angles and amplitude distances of :func:`angle_doppler` (on the echo
    without its clutter fit under ``doa.clutter_suppression`` cancel or monostatic).

    Uses ``doa.music_grid``, ``doa.esprit``, ``doa.restrict_to_sector`` (search only the sector
    |theta| <= system.sector_half_width_deg where targets live), ``doa.clutter_suppression``
    (the angles from :func:`separate_clutter`; the LS distances from the echo itself, or from the
    echo without its clutter fit for ``monostatic``) and the link budget of ``params``.
    Returns a :class:`~rfstudy.core.types.TargetState` sorted by angle; its distances clipped to
    [r_min, R_cell], or (``clip=False``, for a calibration that rescales them,
    :func:`calibrated_distance`) not clipped (a zero amplitude: infinity).
    """
    sector = params.sector_half_width if params.doa.restrict_to_sector else None
    r_lo, r_hi = (params.system.r_min_m, params.system.r_cell_m) if clip else (0.0, np.inf)
    if method == "relax":      # angles and amplitudes of the last fit, on the echo without its clutter fit
        return relax_targets(echo, transmit, n_sources, params, clip=clip)[0]
    if method == "music":
        def estimate(y):
            return music(y, n_sources, grid=params.doa.music_grid, sector=sector)
    elif method == "esprit":
        def estimate(y):
            return esprit(y, n_sources, method=params.doa.esprit, sector=sector)
    else:
        raise ValueError(f"unknown DOA method {method!r}; known: {DOA_METHODS}")
    # doa.clutter_suppression (beyond the paper): the angles from the echo without its clutter fit,
    # or (whiten) from the echo whitened against the fitted clutter's receive covariance
    if params.doa.clutter_suppression == "whiten":
        if method != "music":
            raise ValueError(f"doa.clutter_suppression 'whiten' works with MUSIC only, not {method!r}: "
                             "whitening breaks the shift invariance ESPRIT needs")
        W = clutter_whitening(echo, transmit, params)
        angles, y = music_whitened(W @ echo, n_sources, W, grid=params.doa.music_grid, sector=sector), echo
    else:
        angles, y = separate_clutter(echo, transmit, estimate, params)
    # the LS amplitudes from the echo without the clutter fit where the fit keeps the targets
    # (monostatic: 85-95 % of their power), from the echo itself where it takes most (cancel)
    amp = ls_amplitudes(y if params.doa.clutter_suppression == "monostatic" else echo, transmit, angles,
                        noise_power=params.noise_power_w)
    d = distance_from_amplitude(amp.magnitude, wavelength=params.wavelength, r_min=r_lo, r_max=r_hi,
                                offset_db=params.system.reflectivity_offset_db)
    return TargetState(angles, d)

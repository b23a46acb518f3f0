r"""Cramér-Rao bounds on the targets' angles for one block of eq:vector-echo-mono-dopp.

The block's echo is, with :math:`\mathbf w_q[n] = e^{j2\pi f'_q t_n}\,\mathbf a_t(\theta_q)^H\mathbf s[n]`
the slow-time waveform target q returns under the block's actual transmit matrix
:math:`\mathbf X = [\mathbf s[1],\dots,\mathbf s[N]]`,

.. math:: \mathbf R = \sum_q \beta_q\,\mathbf a_r(\theta_q)\,\mathbf w_q^T
          + \sum_p \gamma_p\,\mathbf a_r(\varphi_p)\,\mathbf v_p^T + \mathbf Z,
          \qquad \mathbf Z \sim \mathcal{CN}(0, \sigma_r^2 \mathbf I)

(:func:`rfstudy.sim.echo.echo`). The clutter enters as coloured Gaussian interference of *known
covariance*: its patches' angles :math:`\varphi_p`, Dopplers and waveforms :math:`\mathbf v_p`
(the same form as :math:`\mathbf w_q`) are known and its coefficients are
:math:`\gamma_p \sim \mathcal{CN}(0, \varsigma_p^2)` independent, so that
:math:`\mathrm{vec}\,\mathbf R` has the covariance
:math:`\mathbf C = \sigma_r^2\mathbf I + \sum_p \varsigma_p^2\,\mathbf g_p\mathbf g_p^H`,
:math:`\mathbf g_p = \mathbf v_p \otimes \mathbf a_r(\varphi_p)`. Without clutter
:math:`\mathbf C = \sigma_r^2 \mathbf I`.

Two bounds, both from the Slepian-Bangs formula :math:`\mathbf F = 2\,\mathrm{Re}\{\mathbf J^H
\mathbf C^{-1}\mathbf J\}` of a Gaussian with a parametrised mean, with the nuisance parameters
projected out (the efficient Fisher information, a Schur complement):

* :func:`receive_only_crb` — the *deterministic* CRB of the receive array (Stoica and Nehorai,
  1989/1990): the per-slot source waveforms :math:`x_q[n] = \beta_q w_q[n]` are all unknown
  (QN complex nuisance parameters), so nothing is known about the transmit side. This bounds
  estimators that use the receive data alone, such as MUSIC and ESPRIT; asymptotically MUSIC
  reaches it for one source. Without clutter it is the classical
  :math:`\mathrm{CRB}^{-1} = \tfrac{2N}{\sigma_r^2}\mathrm{Re}\{(\dot{\mathbf A}^H
  \boldsymbol\Pi^\perp_{\mathbf A}\dot{\mathbf A})\odot\hat{\mathbf P}^T\}`.
* :func:`full_crb` — the CRB of the full model with the known X: per target the angle
  :math:`\theta_q`, the Doppler :math:`f'_q` and the complex amplitude :math:`\beta_q` are
  unknown (4Q real parameters). The angle then also enters through
  :math:`\mathbf a_t(\theta_q)^H\mathbf s[n]`: the transmit aperture carries angle information,
  so this bound is lower. It bounds any unbiased estimator of the angles from the echo and X,
  the learned ones included. The full model is a sub-model of the receive-only one (the
  waveforms are constrained to :math:`\beta_q\mathbf w_q(\theta_q, f'_q)`), so with the same
  :math:`\mathbf C` the full bound is never above the receive-only one.

Every Gram matrix is computed from the Kronecker structure of the columns
(:math:`(\mathbf u\otimes\mathbf a)^H(\mathbf u'\otimes\mathbf a') = (\mathbf u^H\mathbf u')
(\mathbf a^H\mathbf a')`), so nothing of size :math:`N_rN` is formed; the cost per block is
:math:`O((Q+P)^2(N + N_r))`, vectorised over a leading batch axis of blocks. The Fisher matrices
are inverted after a diagonal (Jacobi) scaling, so targets whose SNRs differ by tens of dB are
handled in double precision; an angle with no information gets an infinite bound.

Units: everything in radians (bounds in rad^2); amplitudes and powers in any consistent unit
(only ratios to ``noise_power`` matter).
"""
from __future__ import annotations

import numpy as np

from rfstudy.sim.array import steering


# --------------------------------------------------------------------------------- helpers
def _batch(x, ndim: int, dtype=float) -> np.ndarray:
    """``x`` as an array with a leading batch axis (``ndim`` dims without it)."""
    x = np.asarray(x, dtype=dtype)
    return x[None] if x.ndim == ndim else x


def _steer(theta, n: int):
    """a(theta) and da/dtheta of an n-element lambda/2 ULA, each ``theta.shape + (n,)``."""
    a = steering(theta, n)
    k = np.arange(n)
    return a, (1j * np.pi * np.cos(np.asarray(theta))[..., None] * k) * a


def _invert_diag(F) -> np.ndarray:
    """Diagonal of the inverse of Hermitian positive semi-definite (B, K, K) real matrices, after
    Jacobi scaling; ``inf`` where a parameter carries no information (zero or singular)."""
    F = np.asarray(F, dtype=float)
    d = np.einsum("...ii->...i", F)
    ok = d > 0
    s = np.where(ok, 1.0 / np.sqrt(np.where(ok, d, 1.0)), 0.0)
    Fs = F * s[..., :, None] * s[..., None, :] + np.where(ok, 0.0, 1.0)[..., :, None] * np.eye(F.shape[-1])
    w, V = np.linalg.eigh(Fs)                                     # batched; a safe pseudo-inverse
    good = w > 1e-12 * np.maximum(w.max(axis=-1, keepdims=True), 1e-300)
    V2 = np.abs(V) ** 2
    inv_diag = np.einsum("...ij,...j->...i", V2, np.where(good, 1.0 / np.where(good, w, 1.0), 0.0))
    bad_dir = np.einsum("...ij,...j->...i", V2, (~good).astype(float)) > 1e-9   # touches a null direction
    out = np.where(ok & ~bad_dir, inv_diag * s ** 2, np.inf)
    return out


def _waveforms(X, angles, dopplers, slot_duration: float):
    """w[n] = e^{j 2 pi f t_n} a_t(theta)^H s[n] and dw/dtheta, each (B, N, S)."""
    n_tx, n_slots = X.shape[-2:]
    t = np.arange(n_slots) * slot_duration
    a_t, da_t = _steer(angles, n_tx)                                        # (B, S, Nt)
    phasor = np.exp(2j * np.pi * dopplers[..., :, None] * t)                # (B, S, N)
    w = phasor * (a_t.conj() @ X)                                           # (B, S, N)
    dw = phasor * (da_t.conj() @ X)
    return np.swapaxes(w, -1, -2), np.swapaxes(dw, -1, -2)


def _inputs(X, angles, gains, dopplers, clutter):
    X = _batch(X, 2, complex)
    angles = _batch(angles, 1)
    B = X.shape[0]
    gains = np.broadcast_to(_batch(gains, 1, complex), angles.shape)
    dopplers = np.broadcast_to(_batch(dopplers, 1), angles.shape)
    if clutter is None:
        c_ang = np.zeros((B, 0))
        c_pow = np.zeros((B, 0))
        c_dop = np.zeros((B, 0))
    else:
        c_ang, c_pow, c_dop = clutter
        c_ang = np.broadcast_to(_batch(c_ang, 1), (B, np.shape(c_ang)[-1]))
        c_pow = np.broadcast_to(_batch(c_pow, 1), c_ang.shape)
        c_dop = np.broadcast_to(_batch(c_dop, 1), c_ang.shape)
        if np.any(c_pow < 0):
            raise ValueError("clutter powers must be non-negative")
    return X, angles, gains, dopplers, c_ang, c_pow, c_dop


# --------------------------------------------------------------------------------- the bounds
_ARGS_DOC = """
    Parameters
    ----------
    X : (N_t, N) or (B, N_t, N) complex transmit matrix of the block(s).
    angles, gains, dopplers : (Q,) or (B, Q): true angles [rad], complex coefficients
        :math:`\\beta_q` and Dopplers [Hz] of the targets.
    n_rx : N_r. slot_duration : T_s [s]. noise_power : :math:`\\sigma_r^2` (same unit as |gains|^2).
    clutter : None, or ``(angles, powers, dopplers)``, each (P,) or (B, P): the patches' angles
        [rad], coefficient variances :math:`\\varsigma_p^2 = E|\\gamma_p|^2` and Dopplers [Hz], the
        known-covariance interference of the module docstring.

    Returns
    -------
    (Q,) or (B, Q) bounds on :math:`\\mathrm{var}(\\hat\\theta_q)` [rad^2].
"""


def _fitted_channel(G, X, U1, P1, U2, dA, n_rx: int, terms: int) -> np.ndarray:
    """The full bound's Gram matrix G (B, 3Q, 3Q) of the target columns with the span of the
    monostatic channel's K(N_r + N_t - 1) regressors projected out, block by block:
    G - Y^H (M^H M)^+ Y with Y = M^H J (:class:`rfstudy.estimators.doa.MonostaticClutter`, whose
    structured normal equations and ridge give the pseudo-inverse)."""
    from rfstudy.estimators.doa import MonostaticClutter, slow_basis

    Q, out = dA.shape[-1], G.copy()
    basis = slow_basis(X.shape[-1], terms)
    for b in range(G.shape[0]):
        fit = MonostaticClutter(X[b], n_rx, basis)
        Y = fit.project_outer(P1[b].T, U1[b].T)                           # columns p_c u_c^T, (3Q, K(N_r+N_t-1))
        Y[:Q] += fit.project_outer(dA[b].T, U2[b].T)                      # + da_q (beta w_q)^T on the angles
        Y = Y.T
        out[b] -= Y.conj().T @ fit.solve(Y)
    return out


def _crbs(X, angles, gains, dopplers, *, n_rx, slot_duration, noise_power, clutter, want, fitted_terms: int = 0):
    """Both bounds, sharing the waveforms and the clutter Gram matrices; ``want`` names which;
    ``fitted_terms`` > 0: the full bound with the clutter an unknown monostatic channel of that many
    slow terms (:func:`fitted_clutter_crb`)."""
    squeeze = np.ndim(X) == 2
    X, angles, gains, dopplers, c_ang, c_pow, c_dop = _inputs(X, angles, gains, dopplers, clutter)
    Q, P, n_slots = angles.shape[-1], c_ang.shape[-1], X.shape[-1]
    H = lambda M: np.conj(np.swapaxes(M, -1, -2))                            # noqa: E731
    sigma = np.sqrt(float(noise_power))
    w, dw = _waveforms(X, angles, dopplers, slot_duration)                   # (B, N, Q)
    b = gains[:, None, :] / sigma                                            # beta / sigma
    a_r, da_r = _steer(angles, n_rx)
    A, dA = np.swapaxes(a_r, -1, -2), np.swapaxes(da_r, -1, -2)              # (B, Nr, Q)
    if P:
        v, _ = _waveforms(X, c_ang, c_dop, slot_duration)
        v = v * np.sqrt(c_pow)[:, None, :] / sigma                           # (B, N, P)
        Ac = np.swapaxes(steering(c_ang, n_rx), -1, -2)                      # (B, Nr, P)
        vv, AcAc = H(v) @ v, H(Ac) @ Ac
    out = {}
    if "rx" in want:
        x = w * b                                                            # x_q[n] / sigma
        U, s, _ = np.linalg.svd(A, full_matrices=False)                      # Pi_perp of the targets' a_r
        U = U * (s > 1e-10 * s[..., :1])[..., None, :]
        pdA = dA - U @ (H(U) @ dA)
        F = (H(x) @ x) * (H(dA) @ pdA)                                       # Stoica-Nehorai, (B, Q, Q)
        if P:
            UAc = H(U) @ Ac
            L = np.eye(P) + vv * (AcAc - H(UAc) @ UAc)                       # I + G^H (I (x) Pi_perp) G
            M = (H(x) @ v) * (H(pdA) @ Ac)                                   # D^H (I (x) Pi_perp) G
            F = F - M @ np.linalg.solve(L, H(M))
        out["rx"] = _invert_diag(2.0 * F.real)
    if "full" in want:
        tau = (np.arange(n_slots) / n_slots)[None, :, None]
        # columns [theta (Q) | nu (Q) | amplitude (Q)] = U1 (x) P1 (+ U2 (x) dA on the theta columns)
        U1 = np.concatenate([b * dw, b * (2j * np.pi * tau) * w, w], axis=-1)
        P1 = np.concatenate([A, A, A], axis=-1)
        U2 = b * w
        G = (H(U1) @ U1) * (H(P1) @ P1)
        cross = (H(U1) @ U2) * (H(P1) @ dA)                                  # (B, 3Q, Q)
        G[:, :, :Q] += cross
        G[:, :Q, :] += H(cross)
        G[:, :Q, :Q] += (H(U2) @ U2) * (H(dA) @ dA)
        if P:                                                                # whiten: C^-1 = I - G K^-1 G^H
            YG = (H(U1) @ v) * (H(P1) @ Ac)
            YG[:, :Q] += (H(U2) @ v) * (H(dA) @ Ac)
            K = np.eye(P) + vv * AcAc
            G = G - YG @ np.linalg.solve(K, H(YG))
        if fitted_terms:
            G = _fitted_channel(G, X, U1, P1, U2, dA, n_rx, int(fitted_terms))
        psi, z = slice(0, 2 * Q), slice(2 * Q, 3 * Q)
        Gzz = G[:, z, z]
        ridge = 1e-12 * np.maximum(np.einsum("bii->b", Gzz.real) / Q, 1e-300)   # an unlit target's amplitude
        Gzz = Gzz + ridge[:, None, None] * np.eye(Q)
        F = G[:, psi, psi] - G[:, psi, z] @ np.linalg.solve(Gzz, G[:, z, psi])
        out["full"] = _invert_diag(2.0 * F.real)[:, :Q]
    return {k: (o[0] if squeeze else o) for k, o in out.items()}


def angle_crbs(X, angles, gains, dopplers, *, n_rx: int, slot_duration: float, noise_power: float,
               clutter=None) -> dict[str, np.ndarray]:
    """Both bounds at once, ``{"rx": receive_only_crb(...), "full": full_crb(...)}`` (the clutter's
    Gram matrix, the costly part, is computed once)."""
    return _crbs(X, angles, gains, dopplers, n_rx=n_rx, slot_duration=slot_duration, noise_power=noise_power,
                 clutter=clutter, want=("rx", "full"))


def receive_only_crb(X, angles, gains, dopplers, *, n_rx: int, slot_duration: float, noise_power: float,
                     clutter=None) -> np.ndarray:
    r"""Deterministic (unknown-waveform) CRB of the receive array on each target's angle [rad^2].

    With :math:`\mathbf C` the interference-plus-noise covariance and :math:`\mathbf A = \mathbf
    I_N\otimes\mathbf A_r` (the per-slot waveforms' columns), the efficient Fisher information is
    :math:`2\,\mathrm{Re}\{\mathbf D^H\mathbf C^{-1/2}\boldsymbol\Pi^\perp_{\mathbf C^{-1/2}\mathbf A}
    \mathbf C^{-1/2}\mathbf D\}` with :math:`\mathbf d_q = \mathbf x_q\otimes\dot{\mathbf a}_r(\theta_q)`
    and the true waveforms :math:`x_q[n] = \beta_q w_q[n]`; eliminating the waveforms first (block
    diagonal) and the clutter coefficients second gives :math:`\mathbf D^H\tilde\Pi\mathbf D -
    \mathbf D^H\tilde\Pi\mathbf G(\mathbf I + \mathbf G^H\tilde\Pi\mathbf G)^{-1}\mathbf G^H\tilde\Pi
    \mathbf D` (over :math:`\sigma_r^2`), :math:`\tilde\Pi = \mathbf I_N\otimes\boldsymbol\Pi^\perp_{\mathbf A_r}`.
    """
    return _crbs(X, angles, gains, dopplers, n_rx=n_rx, slot_duration=slot_duration, noise_power=noise_power,
                 clutter=clutter, want=("rx",))["rx"]


def full_crb(X, angles, gains, dopplers, *, n_rx: int, slot_duration: float, noise_power: float,
             clutter=None) -> np.ndarray:
    r"""CRB on each target's angle [rad^2] for the full echo model with the known transmit matrix.

    Unknown per target: angle, Doppler and complex amplitude. The clutter coefficients are
    removed by whitening (:math:`\mathbf C^{-1} = (\mathbf I - \mathbf G\mathbf K^{-1}\mathbf G^H)
    /\sigma_r^2`, :math:`\mathbf K = \mathbf I + \mathbf G^H\mathbf G`), the amplitudes (linear)
    by projection, and the angle-Doppler block of the efficient information is inverted:

    .. math:: \mathbf F_\psi = 2\,\mathrm{Re}\{\boldsymbol\Gamma_{\psi\psi} - \boldsymbol\Gamma_{\psi\beta}
              \boldsymbol\Gamma_{\beta\beta}^{-1}\boldsymbol\Gamma_{\beta\psi}\},

    :math:`\boldsymbol\Gamma` the whitened Gram matrix of the columns :math:`\partial\boldsymbol\mu/
    \partial\theta_q = \beta_q(\dot{\mathbf w}_q\otimes\mathbf a_r + \mathbf w_q\otimes\dot{\mathbf a}_r)`,
    :math:`\partial\boldsymbol\mu/\partial\nu_q = \beta_q(j2\pi\boldsymbol\tau\odot\mathbf w_q)\otimes
    \mathbf a_r` (Doppler normalised by the block duration, :math:`\tau_n = n/N`) and the
    amplitude columns :math:`\mathbf w_q\otimes\mathbf a_r`.
    """
    return _crbs(X, angles, gains, dopplers, n_rx=n_rx, slot_duration=slot_duration, noise_power=noise_power,
                 clutter=clutter, want=("full",))["full"]


def fitted_clutter_crb(X, angles, gains, dopplers, *, n_rx: int, slot_duration: float, noise_power: float,
                      terms: int) -> np.ndarray:
    r"""CRB on each target's angle [rad^2] for the full echo model when the clutter is *estimated
    from the block*: an unknown monostatic channel varying slowly within the block, the model that
    ``doa.clutter_suppression: monostatic`` fits (:class:`rfstudy.estimators.doa.MonostaticClutter`:
    a Toeplitz channel on ``terms`` slow basis rows, K(N_r + N_t - 1) complex coefficients).

    :func:`full_crb` with the clutter as interference of *known* covariance is optimistic: it knows
    the patches' angles, Dopplers and powers. Here nothing of the clutter is known but its
    structure, so its coefficients are deterministic nuisance parameters and the efficient
    information is that of the target columns projected off the span of the regressors
    :math:`\mathbf M`: :math:`\boldsymbol\Gamma = \mathbf J^H\boldsymbol\Pi^\perp_{\mathbf M}\mathbf J`,
    then the amplitudes eliminated as in :func:`full_crb`. A target whose Doppler is within the
    slow basis' reach (a few Hz) is a Toeplitz channel itself and keeps (next to) no angle
    information: a bound of a standard deviation beyond pi, the whole angle domain, is returned as
    infinite (no information; such values are also where the Schur complement cancels to its last
    digits, so they are not reproducible across machines, while bounds below a degree agree to
    1e-10 across the arithmetic settings of tests/arithmetic_spread.py). The clutter's part
    outside the span (what the fit leaves: -29 dB at 3 terms on a quick block) is not in the model:
    this is the bound of the model ``monostatic`` fits, with white noise besides.
    """
    crb = _crbs(X, angles, gains, dopplers, n_rx=n_rx, slot_duration=slot_duration, noise_power=noise_power,
                clutter=None, want=("full",), fitted_terms=int(terms))["full"]
    return np.where(crb < np.pi ** 2, crb, np.inf)


receive_only_crb.__doc__ += _ARGS_DOC
full_crb.__doc__ += _ARGS_DOC


def single_source_crb(n_rx: int, theta: float, snapshot_power: float, noise_power: float) -> float:
    r"""Closed form of :func:`receive_only_crb` for one source in white noise [rad^2].

    .. math:: \mathrm{CRB}(\theta) = \frac{\sigma_r^2}{2\sum_n |x[n]|^2\,\|\boldsymbol\Pi^\perp_{\mathbf a}
              \dot{\mathbf a}\|^2},\qquad \|\boldsymbol\Pi^\perp_{\mathbf a}\dot{\mathbf a}\|^2
              = \pi^2\cos^2\theta\,\frac{N_r^2 - 1}{12}

    for the unit-norm steering vector of :func:`rfstudy.sim.array.steering`;
    ``snapshot_power`` is :math:`\sum_n |x[n]|^2`.
    """
    return float(noise_power / (2.0 * snapshot_power * np.pi ** 2 * np.cos(theta) ** 2 * (n_rx ** 2 - 1) / 12.0))


def root_sum_deg(crb_rad2, mask=None, axis: int = -1) -> np.ndarray:
    r"""The RSSE a perfect estimator would reach, :math:`\sqrt{\sum_q \mathrm{CRB}_q}` in degrees,
    over the targets where ``mask`` is true (all by default); NaN where no target is selected."""
    c = np.asarray(crb_rad2, dtype=float)
    m = np.ones(c.shape, bool) if mask is None else np.asarray(mask, bool)
    s = np.where(m, c, 0.0).sum(axis=axis)
    return np.where(m.any(axis=axis), np.degrees(np.sqrt(s)), np.nan)

r"""Beyond the paper: ``ddpm_plus`` and ``cnn_plus``, learned trackers whose conditioner the echo
can identify (arXiv 2510.25464 reproduced in notebooks 01-05; this module is notebook 07's).

The paper's C-DDPM conditions on c_l = Norm_c([z_l, E_l]) (a VAE code of the raw echo) and
predicts the 3Q-vector of the next state ordered by target index. Notebook 05 shows it never
reads that conditioner. The trackers here change five things, each a named parameter of the
``plus:`` section that both share (params/paper.yaml; ``ddpm_plus:`` and ``cnn_plus:`` hold only
each model's own keys, so the two models are compared on the same rows by construction):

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
   rounds (:func:`rfstudy.study.pretraining.rollout_rows`): the pre-trained tracker runs its own closed loop on new scenes
   and learns from the priors it produces itself.
3b. **Rows on the tracks of a constant-velocity filter** (``base_tracker: cv``, with
   ``history_blocks``; :mod:`rfstudy.trackers.plus.history`): the rows are the tracks of the study's
   ``cv`` tracker on the same detections, each with its prediction of block l+1 (the base row),
   rates, the innovation of its detection, the nearest other detection, its illumination, its
   misses, its predicted std and the innovations of the last ``history_blocks`` blocks; the model
   learns the correction to the filter's prediction (what a snapshot cannot give: motion and
   association over blocks). The window never holds the model's own output, so there is no
   exposure bias to fight.
4. **Residual prediction** (``residual: true``): the model predicts x_{l+1,q} minus the packed
   state of its base (the track's estimate, or the subspace estimate without recurrence).
5. **The echo is validated before it is trusted** (``validate_echo: true``). In the training
   blocks the truth is known, so at the first inference block the tracker decides once
   (:class:`~rfstudy.trackers.plus.components.EchoGate`): two echo-free predictions are fitted on the first half of the
   training blocks, the *rank prior's* angles (:func:`rfstudy.study.pretraining.rank_prior`: the mean q-th target in angle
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
cached per process (:func:`rfstudy.study.pretraining.pretrained`), so every seed starts from the same model.

``ddpm_plus`` samples K = ``n_samples`` draws per target with classifier-free guidance
(eq:ddpm_score, weight ``guidance_weight``, conditioner dropped with ``p_drop`` in training)
inside the reverse step of eq:reverese_DDPM, on the library's :class:`~rfstudy.models.ddpm.Denoiser`;
``cnn_plus`` regresses the same rows with the library's :class:`~rfstudy.models.cnn.CNNRegressor`
(K = 1), so a gain of one over the other is the model's, not the features'.

**Where the parts live.** The tracker is assembled (:mod:`~rfstudy.trackers.plus.tracker`) from
a detector, an association, a track store, an echo gate and frozen normalisers
(:mod:`~rfstudy.trackers.plus.components`), fed by the rows of
:mod:`~rfstudy.trackers.plus.rows` (or of the cv tracks, :mod:`~rfstudy.trackers.plus.history`),
with one model head per method. What needs simulated scenes
(pre-training rows, rollouts, the rank prior) and the per-process caches of the pre-trained
models are in the study layer, :mod:`rfstudy.study.pretraining`, which gives these trackers
what they need before a run's first block.
"""
from rfstudy.trackers.plus.components import SUBSPACES, associate  # noqa: F401
from rfstudy.trackers.plus.rows import FEATURES_RECURRENT, FEATURES_SNAPSHOT, pack_rows, unpack_rows  # noqa: F401
from rfstudy.trackers.plus.tracker import CNNPlusTracker, DDPMPlusTracker, PlusTracker, per_target_sample  # noqa: F401

#: beams of the pre-training rows (``pretrain_beams``): ``policy`` = ``beams.policy`` on the noisy
#: truth; or one policy of rfstudy.estimators.beams for those rows only (``random``: beams that say
#: nothing about where the targets are)
PRETRAIN_BEAMS = ("policy", "predicted", "oracle", "random", "fixed")

# rfstudy: the paper's parameters (Section IV, Tables I-II) and every study decision.
# This file is the single source of defaults AND the schema: other profiles inherit from it and
# may only override keys that exist here, with values of the same type.
# Units: powers in dBm (key says so), angles in degrees in this file (key says so), distances in m.
# "STUDY DECISION" marks a value the paper (arXiv 2510.25464) leaves open; docs/decisions.md says why for each.

profile: paper
seeds: [0, 1, 2]            # STUDY DECISION: seeds for the confidence bands over scenes (paper: unstated)

system:
  carrier_hz: 2.8e+10       # f = 28 GHz
  n_tx: 32                  # N_t transmit antennas (ULA, lambda/2)
  n_rx: 32                  # N_r receive antennas (ULA, lambda/2)
  n_slots: 64               # N slots per block
  slot_duration_s: 1.0e-3   # T_s; T_blk = N T_s = 64 ms
  n_blocks: 5000            # L
  n_train_blocks: 400       # L_train
  n_beams: 8                # M_s probing beams per block
  codebook_size: 32         # N_s, DFT codebook (STUDY DECISION 1: beam k steers to sin(theta_k) = -1 + 2k/N_s)
  tx_power_dbm: 43.0        # P_Tx
  noise_power_dbm: -90.0    # sigma_r^2 per receive antenna per slot
  r_min_m: 10.0             # r_min
  r_cell_m: 50.0            # R_cell
  sector_half_width_deg: 60.0   # targets and clutter live in theta in [-pi/3, pi/3]
  symbols: qpsk             # STUDY DECISION 2: unit-modulus QPSK, independent over beams, slots, blocks (qpsk | gaussian)
  reflectivity_offset_db: 0.0   # STUDY DECISION (beyond the paper): scales every target coefficient by 10^(dB/20); 0 = paper's link budget
  initial_beams: spread     # STUDY DECISION: first block's beams (spread = M_s codebook beams evenly over the sector | random)

scene:
  n_targets: 9              # Q of the over-blocks figure (Fig. 2)
  q_values: [3, 6, 9, 12, 15]   # Q values of the over-Q figure (Fig. 3); STUDY DECISION (paper's axis is unlabelled)
  acceleration_std_mps2: 1.0    # zero-mean, unit-variance Gaussian acceleration per axis (nearly-constant velocity)
  turn_duration_blocks: 4       # STUDY DECISION 4: a random turn is spread evenly over this many blocks
  heading_jitter_deg: 1.0       # STUDY DECISION 5: per-block jitter of the body heading around the velocity direction
  heading_follow: 0.5           # STUDY DECISION 5: body heading psi <- psi + k*wrap(velocity direction - psi) + jitter, k in (0, 1]
  log_amp_ar: 0.995             # AR(1) coefficient of the log-amplitude around its nominal level
  log_amp_noise: stationary    # STUDY DECISION 5: sigma_A,dB is the stationary std of the log-amplitude ("small RCS fluctuations") | the per-block innovation std (innovation)
  glint_aspect_deg: 20.0        # STUDY DECISION 5: glints are gated to aspect angles within this of broadside
  types:                        # Table II; Q split evenly over the types (as even as possible)
    pedestrian:
      speed_mps: 1.5
      turn_prob: 0.3
      turn_std_deg: 20.0
      log_amp_std_db: 0.8
      glint_prob: 0.02
      glint_db: 4.0
      phase_ar: 0.985
      phase_velocity_std_deg: 0.8
      sign_flip_prob: 0.02
    car:
      speed_mps: 15.0
      turn_prob: 0.1
      turn_std_deg: 5.0
      log_amp_std_db: 0.3
      glint_prob: 0.01
      glint_db: 6.0
      phase_ar: 0.995
      phase_velocity_std_deg: 0.15
      sign_flip_prob: 0.005
    drone:
      speed_mps: 20.0
      turn_prob: 0.2
      turn_std_deg: 10.0
      log_amp_std_db: 1.0
      glint_prob: 0.08
      glint_db: 10.0
      phase_ar: 0.975
      phase_velocity_std_deg: 1.2
      sign_flip_prob: 0.05

clutter:
  n_patches: 100            # N_c rank-one static patches, angle U[-pi/3, pi/3], distance U[r_min, R_cell]
  total_power_dbm: -55.0    # STUDY DECISION 3: mean received clutter power per rx antenna per slot, summed over patches
  ar_coef: 0.99             # STUDY DECISION 3: rho_c of alpha_p (paper: not given)
  doppler_std_hz: 5.0       # sigma_f of the per-patch Doppler f'_p ~ N(0, sigma_f^2)
  power_reference: block    # STUDY DECISION 3: scale to total_power_dbm under each block's transmit X (block) | once under an isotropic transmit of P_Tx (isotropic)

features:
  ema_rate: 0.01            # STUDY DECISION: EMA rate of Norm_c and Norm_x (mu <- (1-r) mu + r x)
  ema_eps: 1.0e-6           # epsilon of eq:cond_norm_sinonly
  echo_input: raw           # STUDY DECISION (beyond the paper): what the VAE encodes: raw = the paper's R_l (eq:vae_rms_norm) | beamspace = |F_r^H R_l| / sqrt(N), the receive-beam magnitudes, free of the Doppler phase (replaces a zero-Doppler matched filter R X^H / N that lost 10-18 dB at target speeds) | covariance = R_l R_l^H / N

vae:
  latent_dim: 128           # d_z (Table I)
  hidden: 256               # hidden size (Table I); STUDY DECISION: MLP encoder 2*N_r*N -> hidden -> hidden -> 2*d_z, mirrored decoder, SiLU, unit-variance Gaussian decoder
  lr: 1.0e-3                # Table I
  epochs_per_block: 8       # Table I
  buffer_size: 256          # STUDY DECISION: replay buffer of recent echoes for the online ELBO steps
  batch_size: 64            # STUDY DECISION
  update_in_inference: true # STUDY DECISION: the ELBO needs no labels, so Algorithm 1 line 7 runs in every block

ddpm:
  hidden: 512               # U-Net base width (Table I)
  n_levels: 2               # STUDY DECISION: U-Net depth; widths hidden, hidden/2, ... on the down path
  lr: 2.0e-4                # Table I
  epochs_per_block: 8       # Table I
  n_steps: 200              # T_d (Table I)
  n_samples: 128            # K (Table I)
  guidance_weight: 3.0      # w (Table I)
  tau_start: 1.0e-4         # linear variance schedule (Table I)
  tau_end: 1.0e-2
  p_drop: 0.05              # conditioner-drop probability (Table I)
  buffer_size: 4096         # replay buffer B (Section IV)
  batch_size: 256           # STUDY DECISION: minibatch size
  sigma: beta               # STUDY DECISION: reverse-step variance sigma_t^2 = tau_t (beta) | posterior tilde-tau_t
  time_embed_dim: 128       # STUDY DECISION: sinusoidal time-embedding size
  device: auto              # auto | cpu | cuda: where the DDPM tracker's U-Net and VAE run (auto = cuda when present)
  sampler: ddpm             # ddpm = the paper's reverse process over all T_d steps (eq:reverese_DDPM) | ddim = DDIM (Song et al. 2021) on the same trained denoiser over ddpm.sample_steps of the T_d steps; STUDY DECISION: ddim is an option beyond the paper (notebook 03 compares them)
  sample_steps: 0           # DDIM steps S (evenly spaced in 1..T_d, T_d and 1 included); 0 = T_d; read only with sampler ddim
  ddim_eta: 0.0             # DDIM noise eta in [0, 1]: 0 = deterministic given x_T; 1 = DDPM-like posterior noise; read only with sampler ddim

cnn:
  lr: 1.0e-3                # STUDY DECISION (paper: unstated)
  epochs_per_block: 8       # STUDY DECISION: same as the DDPM
  batch_size: 256           # STUDY DECISION
  buffer_size: 4096         # STUDY DECISION: same replay buffer as the DDPM
  kernel_size: 3            # STUDY DECISION: Conv1d kernel ('same' padding; paper: unstated)
  device: auto              # auto | cpu | cuda: where the CNN tracker's network and VAE run (auto = cuda when present)

optim:                      # the optimiser of every learned model (VAE, DDPM, CNN, ddpm_plus, cnn_plus and their pre-training): Adam with each model's lr (Table I)
  adam: fused               # STUDY DECISION (implementation; docs/decisions.md, The optimiser): fused = one fused kernel per step (the VAE update 531 -> 352 ms per paper block, bench floor 70.3 -> 77.1 %, 72.6 -> 73.3 %, 56.9 -> 66.6 % in three runs), the same update as the others up to float rounding | foreach = torch's multi-tensor Adam, bit-identical to loop (the default until 2026-12-20) | loop = torch's per-tensor Adam (its CPU default)

kf:
  mode: correct             # STUDY DECISION 8: correct (MUSIC+LS updates in inference) | predict (prediction only)
  accel_std_angle_deg_s2: 30.0    # STUDY DECISION: CV process noise, angular acceleration std (straight motion at 15 m/s, 30 m: |theta''| = 2|d'theta'|/d ~ 30 deg/s^2)
  accel_std_distance_mps2: 5.0    # STUDY DECISION: CV process noise, radial acceleration std (d theta'^2 + 1 m/s^2 random acceleration ~ 5 m/s^2)
  meas_std_angle_deg: 2.0         # STUDY DECISION: measurement noise of the MUSIC angle
  meas_std_distance_m: 10.0       # STUDY DECISION: measurement noise of the LS distance
  truth_meas_std_angle_deg: 0.1   # STUDY DECISION: measurement noise assumed for truth corrections in training
  truth_meas_std_distance_m: 0.1
  init_rate_std_angle_deg_s: 60.0   # STUDY DECISION: prior std of the angular rate when a track starts (a car at 15 m/s crossing at 10 m: ~86 deg/s)
  init_rate_std_distance_mps: 15.0  # STUDY DECISION: prior std of the range rate when a track starts
  gate_prob: 0.0            # STUDY DECISION (beyond the paper): chi-square gate on the inference corrections; a matched MUSIC+LS estimate corrects its track only if its squared Mahalanobis innovation is below the chi2(2) quantile of this probability; 0 = no gate (the default: the numbers of the study as it was)

cv:                         # BEYOND THE PAPER: method cv, a gated constant-velocity tracker on the subspace estimates (rfstudy.trackers.cv); tuned on the tuning seeds 100-104 only
  detector: relax           # STUDY DECISION (tuned on seeds 100-119, docs/decisions.md, "The angle-Doppler detector"): detections per block: relax = the Q scatterers of the angle-Doppler fit on the block's own model (rfstudy.estimators.doa.angle_doppler: angles and amplitude distances; separates by Doppler what the receive array cannot) | esprit | music = that estimator's Q angles with LS distances (esprit: the default until 2026-12-20)
  association: mahalanobis  # STUDY DECISION (tuned on seeds 100-104, docs/decisions.md): assignment of estimates to tracks: mahalanobis = global nearest neighbour on the squared Mahalanobis distance of the (theta, d) innovation with a missed-detection hypothesis per track at the chi2_2 gate of gate_prob (Stone Soup GNN's) | angle = Hungarian on |delta theta|, pairs kept inside gate_deg
  gate_deg: 4.0             # STUDY DECISION (tuned on seeds 100-104, docs/decisions.md): association angle: an estimate updates the track it is assigned to only within this many degrees
  gate_prob: 0.9999         # STUDY DECISION: association mahalanobis: gate probability P_G, the pair kept inside sqrt(chi2_2(P_G)) (1.0 = no gate)
  restart_misses: 3         # STUDY DECISION: a track that many blocks in a row without an estimate restarts on the nearest free estimate
  restart_window_deg: 0.0   # STUDY DECISION (tuned on seeds 100-109, docs/decisions.md, "Where a lost track restarts": no gain): a restarting track takes only a free estimate within this many degrees of its prediction, else it coasts on (0 = the nearest free estimate anywhere)
  motion: polar             # STUDY DECISION (beyond the paper; rfstudy.trackers.kalman.straight_motion, docs/decisions.md, "Straight-line motion in the filter's time update"): the filter's time update: polar = theta and d each at constant rate (the KF's, decision 8) | straight = each track on the straight line of its Cartesian velocity (the scene's motion, decision 4: the range rate gains d theta_dot^2 T, the angular rate -2 d_dot theta_dot T / d), the covariance by that map's Jacobian
  reflect_at_edges: true    # STUDY DECISION (tuned on seeds 100-119, docs/decisions.md, "Targets that turn at the sector's edge"): the filter's time update reflects a prediction that leaves the sector (theta) or [r_min, R_cell] (d) as the scene reflects its targets, negating that rate (false: the plain constant-velocity prediction, clipped for the beams only)
  max_step_deg: 0.0         # STUDY DECISION: an assigned estimate farther than this in angle from the track's prediction does not update it (0 = no limit, the statistical gate only); 2 in the clutter (docs/decisions.md, tuned on seeds 100-104)
  merge_deg: 1.0            # STUDY DECISION (beyond the paper, tuned on seeds 100-119; docs/decisions.md, "An unresolved pair coasts"): a track whose prediction lies within this many degrees of another track's is one of a pair the detector may not resolve (one merged and one spurious detection, and the spurious one takes a track's angular rate); 0 = every track is updated
  merge_step_deg: 1.0       # STUDY DECISION: ... a track of such a pair coasts only where its assigned detection lies farther than this from its prediction in angle (the spurious detection of an unresolved pair; in degrees, not innovation stds: the filter's predicted std, about 1.4 deg, is several times its steady-state error)
  merge_rate_mps: 0.05      # STUDY DECISION: ... and whose detection carries the Doppler of the other track's detection within this [m/s] modulo the span (a sidelobe of the merged detection has its Doppler; two targets the angle-Doppler fit resolves differ by more than its resolution, 0.08 m/s; 0 = any Doppler)
  merge_blocks: 3           # STUDY DECISION: the most blocks in a row a track coasts so (then it is updated again)
  accel_std_angle_deg_s2: 300.0   # STUDY DECISION (tuned on seeds 100-104): CV process noise, angular acceleration std (the targets turn: 30 lags behind)
  accel_std_distance_mps2: 5.0    # STUDY DECISION: CV process noise, radial acceleration std
  meas_std_angle_deg: 0.5         # STUDY DECISION: measurement noise of the ESPRIT angle (lit targets: near the CRB)
  meas_std_distance_m: 20.0       # STUDY DECISION: measurement noise of the LS distance (unit reflectivity assumed: poor)
  truth_meas_std_angle_deg: 0.1   # STUDY DECISION: truth corrections in training
  truth_meas_std_distance_m: 0.1
  init_rate_std_angle_deg_s: 60.0   # STUDY DECISION: prior std of the angular rate when a track (re)starts
  init_rate_std_distance_mps: 15.0  # STUDY DECISION: prior std of the range rate when a track (re)starts
  calibration_blocks: 32          # STUDY DECISION (beyond the paper, tuned on seeds 100-104; rfstudy.trackers.cv, docs/decisions.md, "Distances from amplitudes need each target's level"): the last this-many training blocks measure each track's reflectivity level (median of 40 log10(d_true / d_detection)), which scales its detections' amplitude distances in inference; 0 = none (unit reflectivity, decision 7)
  calibrated_std_distance_m: 1.0  # STUDY DECISION (tuned on seeds 100-104): measurement noise of a calibrated distance (replaces meas_std_distance_m where calibration_blocks > 0)
  range_rate: doppler       # STUDY DECISION (beyond the paper, tuned on seeds 100-104; rfstudy.trackers.cv, docs/decisions.md, "The range rate from the Doppler"): none = the filter measures (theta, d) only | doppler = also the range rate of its detection's Doppler (cv.detector relax only: f' = 2 d_dot / lambda, aliased modulo lambda / (2 T_s) = 5.35 m/s and unwrapped about the track's prediction), which the distance integrates
  doppler_std_mps: 0.01     # STUDY DECISION: measurement noise of the Doppler range rate [m/s] (RELAX at +100 dB: median error 5e-5 m/s, 99 % below 1e-3)
  doppler_distance_std_m: 10.0  # STUDY DECISION (tuned on seeds 100-104: 1 m loses the tracks whose level is off; docs/decisions.md): measurement noise of an amplitude distance given to a track whose range rate the Doppler holds (its error is then the level's slowly varying bias, not white noise)
  doppler_check_blocks: 24  # STUDY DECISION: W of the lock's check: a track whose distance innovations over its last W Doppler blocks drift by more than half a span a block forgets its range rate and learns it again (0 = no check)
  doppler_unwrap_sigmas: 2.5  # STUDY DECISION: a Doppler is unwrapped and used only where this many predicted range-rate stds lie within half the ambiguity (a new track first learns its rate from the distances), and only within this many of the prediction
  doppler_association_std_mps: 0.0  # STUDY DECISION (tuned on seeds 100-104, docs/decisions.md, "The range rate in the association": no gain): the range rate in the association: a locked track's cost adds the squared wrapped innovation of the detection's Doppler rate, nu^2 / (P_rr + sigma_v^2 + this^2) (the turns' change of rate a block), its gate a 3-dimensional one at gate_prob (cv.association mahalanobis only); 0 = the association on (theta, d) alone
  doppler_gate_mps: 0.0     # STUDY DECISION (beyond the paper; docs/decisions.md, "Straight-line motion in the filter's time update"): a Doppler whose unwrapped rate lies farther than this from its reference is not used that block (0 = every one is: the unwrapping alone follows the turns)
  doppler_bounce_mps: 0.0   # STUDY DECISION (beyond the paper; docs/decisions.md, "A bounce read from the Doppler"): a track within a block's travel of r_min or R_cell unwraps its Doppler about both sides of the arc (its predicted rate and the reflected one) and goes to the side whose residual is smaller by more than this [m/s] (0 = the prediction's side)
  level_refit_blocks: 0     # STUDY DECISION (beyond the paper; rfstudy.trackers.cv, docs/decisions.md, "A track's level refitted in inference": not separable, no gain): W of the level's refit: a track whose range rate the Doppler holds keeps its last W (amplitude distance, integral s of its range rate) pairs; where their Theil-Sen line r = g (s + D) says another level g and the distance s + D (the Doppler gives the distance up to a constant, the amplitudes up to a factor), with the track moving radially by level_refit_span_m or more, the track takes that level and that distance (0 = the calibration blocks' level for good)
  level_refit_span_m: 5.0   # STUDY DECISION: the radial excursion over the refit's window that makes the level and the offset separable [m]
  level_refit_min_db: 1.5   # STUDY DECISION: the level difference a refit must show to be taken [dB] (and level_refit_sigmas of its standard error)
  level_refit_sigmas: 4.0   # STUDY DECISION: how many standard errors of the fitted slope (from the residuals' MAD) the new level must lie from the old one

stonesoup:                  # BEYOND THE PAPER: detect-then-track baselines stonesoup_gnn / stonesoup_jpda on Stone Soup (rfstudy.trackers.stonesoup)
  detector: esprit          # STUDY DECISION (tuned on seeds 100-104, docs/decisions.md): detections per block = this estimator's Q angles with LS distances (music | esprit), the field's detect-then-track on a subspace estimator; relax = cv's angle-Doppler detections (notebook 07 runs the GNN on them too: stonesoup_gnn_relax)
  reflect_at_edges: true    # STUDY DECISION (tuned on seeds 100-109, as cv.reflect_at_edges; polar only): the transition reflects a prediction that leaves the sector or [r_min, R_cell] (rfstudy.trackers.stonesoup.reflecting_transition, Stone Soup's ExtendedKalmanPredictor)
  coordinates: polar        # STUDY DECISION: state space: polar = nearly-constant velocity in (theta, d), linear (theta, d) measurement, Kalman update | cartesian = NCV in (x, y), bearing-range measurement
  updater: extended         # cartesian only: extended (EKF) | unscented (UKF)
  meas_std_angle_deg: 0.5         # STUDY DECISION (tuned on seeds 100-104): detection angle std (ESPRIT on a lit target at high SNR: near the CRB; = cv.meas_std_angle_deg)
  meas_std_distance_m: 10.0       # STUDY DECISION: detection distance std of the LS amplitude inversion (= kf.meas_std_distance_m)
  truth_meas_std_angle_deg: 0.1   # STUDY DECISION: training corrections with the truth, as the KF (kf.truth_meas_std_*)
  truth_meas_std_distance_m: 0.1
  calibration_blocks: 0           # STUDY DECISION (tuned on seeds 100-104, docs/decisions.md, "Distances from amplitudes need each target's level"): as cv.calibration_blocks, the last this-many training blocks measure each output's reflectivity level and the track it owns sees every detection's amplitude distance scaled by it (rfstudy.trackers.stonesoup.calibrating_hypothesiser); 0 = none (the default: it costs the Stone Soup trackers their angles; notebook 07 runs the calibrated GNN as a reference)
  calibrated_std_distance_m: 1.0  # STUDY DECISION: distance std of a calibrated detection (as cv.calibrated_std_distance_m)
  accel_std_angle_deg_s2: 300.0   # STUDY DECISION (tuned on seeds 100-104): polar NCV acceleration std (= cv.accel_std_angle_deg_s2: the targets turn); spectral density q = std^2 T
  accel_std_distance_mps2: 5.0    # STUDY DECISION: polar NCV radial acceleration std (= kf.accel_std_distance_mps2)
  accel_std_xy_mps2: 5.0          # STUDY DECISION: cartesian NCV acceleration std per axis
  init_rate_std_angle_deg_s: 60.0   # STUDY DECISION: polar prior std of the angular rate of a new track (= kf)
  init_rate_std_distance_mps: 15.0  # STUDY DECISION: polar prior std of the range rate of a new track (= kf)
  init_speed_std_mps: 15.0          # STUDY DECISION: cartesian prior std of each velocity component of a new track
  gate_prob: 0.9999         # STUDY DECISION (tuned on seeds 100-104): gate probability P_G; GNN: Mahalanobis gate sqrt(chi2_2(P_G)) (1.0 = no gate); JPDA: the PDA gate
  prob_detect: 0.9          # STUDY DECISION: JPDA detection probability P_D (clutter density Q (1 - P_D) / V over the sector x [r_min, R_cell])
  confirm_m: 2              # STUDY DECISION: M of M-of-N confirmation of a tentative track
  confirm_n: 3              # STUDY DECISION: N of M-of-N (blocks since the tentative track's first detection)
  delete_misses: 3          # STUDY DECISION: a confirmed track with no detection in its last this-many blocks is deleted
  duplicate_blocks: 8       # STUDY DECISION (tuned on seeds 100-109, docs/decisions.md): of two confirmed tracks whose positions agree (below the gate next) in each of their last this-many blocks one is deleted (JPDA's track coalescence; rfstudy.trackers.stonesoup.duplicate_tracks); 0 = no test
  duplicate_gate_prob: 0.5  # STUDY DECISION: the duplicate test's gate, chi2_2 quantile at this probability on the squared Mahalanobis distance of the two positions under the sum of their covariances
  jpda_max_q: 0             # STUDY DECISION: above this Q stonesoup_jpda associates by GNN (diag_ss_jpda = 0); 0 = JPDA at every Q
  max_step_deg: 0.0         # STUDY DECISION: GNN (tracks and initiation): a detection farther than this in angle from a track's prediction is not a hypothesis (0 = no limit, the Mahalanobis gate only); as cv.max_step_deg

doa:
  music_grid: 2048          # STUDY DECISION: MUSIC pseudo-spectrum grid, uniform in sin(theta) over [-1, 1), before Newton refinement
  esprit: tls               # STUDY DECISION: tls | ls
  restrict_to_sector: true  # STUDY DECISION: MUSIC searches (ESPRIT clips to) |theta| <= sector_half_width_deg, where targets live; false = full (-pi/2, pi/2)
  clutter_suppression: none # BEYOND THE PAPER: none (the paper's) | cancel = MUSIC/ESPRIT (and every tracker on their estimates) on the echo minus its LS fit on the known probing at the Doppler bins |k| <= cancel_doppler_bins (rfstudy.estimators.doa.cancel_static): the static clutter patches go, moving targets stay | monostatic = the same with the clutter's channel Toeplitz, as every monostatic scatterer's a_r a_t^H is (rfstudy.estimators.doa.MonostaticClutter, separate_clutter): 189 regressors of 2048 with 3 slow terms instead of cancel's 1792, so a moving target keeps about 90-97 % of its power instead of 12 % | whiten = MUSIC only, on the echo spatially whitened against the receive covariance of the monostatic fit's clutter plus the noise (rfstudy.estimators.doa.clutter_whitening, music_whitened): nulls the clutter's directions without using the transmit side
  cancel_doppler_bins: 3    # BEYOND THE PAPER (tuned on seeds 100-104, docs/decisions.md): K of cancel, bins of 1/(N T_s) = 15.6 Hz around zero Doppler (needs (2K+1) M_s < N)
  monostatic_terms: 3       # BEYOND THE PAPER (docs/decisions.md): K of monostatic, the polynomial terms of the clutter's slow variation within a block (rfstudy.estimators.doa.slow_basis; needs K (N_r+N_t-1) < N_r N)
  monostatic_iterations: 6 # BEYOND THE PAPER (docs/decisions.md): rounds of monostatic's alternating fit, targets at the estimated angles out, the clutter fitted again (rfstudy.estimators.doa.separate_clutter); 0 = the clutter fit alone

metrics:
  eta: 1.0e-3               # STUDY DECISION: eta of eq:per-target-loss-split (rad^2 per m^2)
  gospa_c_deg: 10.0         # STUDY DECISION: GOSPA cut-off, in the per-target loss expressed in degrees
  gospa_p: 2                # GOSPA order p (alpha = 2)

beams:                      # beam selection (Section III-C, eq:beam-score; Algorithm 1 lines 15-16)
  weight: d4                # varrho_q of eq:beam-score: d4 = d_q^4 (Section IV) | none (varrho_q = 1)
  policy: predicted         # beams probed in block l+1: predicted (eq:beam-score on the tracker's own K samples, Algorithm 1) | fixed (the initial beams, never changed) | random (M_s distinct random codebook beams per block) | oracle (eq:beam-score on the true next state: an upper bound); STUDY DECISION: the non-predicted policies exist only for the comparison of notebook 04
  score_over: samples       # what eq:beam-score averages over: samples (the K predicted samples, as the paper) | point (their point estimate only, Prediction.point()); STUDY DECISION: point exists for notebook 07's test of what the predictive spread gives the beams

# Beyond the paper (notebook 07, rfstudy.trackers.plus): a learned tracker whose conditioner the echo can
# identify. Evaluation seeds are the profile's `seeds` (quick: [0, 1] plus 2 for the 3-seed claim, fixed
# before any tuning); tuning used seeds 100-104 only; pre-training uses scenes pretrain_seed + i, i <
# pretrain_scenes (>= 10000, disjoint from both). Every key is a STUDY DECISION (the paper has no such method).
plus:                       # what ddpm_plus and cnn_plus share: the per-target rows (subspace estimates or cv tracks), the track management, the echo gate and the offline pre-training; so the two models are compared on the same rows by construction
  subspace: esprit          # the block's subspace estimate in the conditioner: esprit | music (angles + LS distances, rfstudy.estimators.doa)
  recurrent: false          # false = rows are the block's subspace estimates sorted by angle, with their rank (a set estimator, scored by assignment); true = condition on the tracker's own estimate of block l (and its last change) with the subspace estimate associated to it (tracks, scored by assignment). Tuned on seeds 100-102 (quick, Q = 9): +100 dB no clutter, angle RSSE 8.5 deg (false) vs 10.6 (true), ESPRIT 10.0; the paper's link budget 41.3 deg (false) vs 115.8 (true; 127.9 with pretrain_rollouts 1), the echo-free grid 37.2, train-mean 74.3
  base_tracker: cv          # BEYOND THE PAPER (tuned on seeds 100-104, docs/decisions.md): none = the rows of `recurrent`; cv = rows are the tracks of the gated constant-velocity filter (section cv, rfstudy.trackers.plus.history) on the subspace estimates, with their prediction, rates, innovations and a window of history_blocks past innovations (needs recurrent: false)
  distance_from: base       # STUDY DECISION (tuned on seeds 100-104, docs/decisions.md, "The range rate from the Doppler"): the predicted distance of a row: model = the model's (its correction of the base) | base = with base_tracker cv, the base row's own (the track's prediction, which integrates the Doppler under cv.range_rate doppler): the model corrects the angles only (the sorted rows of base_tracker none keep the model's)
  history_blocks: 4         # base_tracker cv: the window of past innovations and association flags in the conditioner
  residual: true            # predict x_{l+1,q} minus the packed base state (own estimate, or subspace estimate when not recurrent); false = the state itself
  validate_echo: true       # use the echo in inference only if the block's subspace estimates beat an echo-free fallback on the second half of the training blocks (angle RSSE by assignment; the fallback, the better of the rank prior at the scene's mean distance and the scene's own mean sorted targets, fitted on the first half); else predict the fallback, so the tracker does not invent targets it cannot see (false = always the model). Chosen on tuning seeds 100-104 (quick, the paper's link budget)
  prior_scenes: 64          # the rank prior: mean q-th target in angle order over every block of this many simulated scenes (seeds pretrain_seed + i, trajectories only; for targets spread uniformly over the sector the echo-free grid, with the scene model's distances)
  gate_deg: 3.0             # association gate: a subspace estimate farther than this from the track is not associated
  reacquire_blocks: 3       # track management: a track unassociated this many blocks in a row jumps to the nearest free, lit subspace estimate (0 = never)
  reacquire_illumination: 0.1   # ... lit = transmit illumination of its direction at least this (1 = on a beam peak at full power)
  prior_noise_deg: [0.05, 3.0]  # training rows: the truth of blocks l, l-1 perturbed by a per-target error, log-uniform in this range [deg]
  prior_noise_m: 1.0        # ... and this many metres of distance error per degree of angle error
  prior_correlation: 0.8    # correlation of the perturbations of blocks l-1 and l (the velocity feature's noise shrinks as it grows)
  pretrain_scenes: 10       # offline pre-training on this many simulated scenes (0 = none, the paper's online phase only)
  pretrain_seed: 10000      # first pre-training scene seed (must exceed every evaluation seed)
  pretrain_blocks: 300      # blocks per pre-training scene (0 = system.n_blocks)
  pretrain_epochs: 10       # epochs over the pre-training rows
  pretrain_beams: policy    # beams of the pre-training blocks: policy (beams.policy on the noisy truth) | predicted | oracle | random | fixed
  rehearsal_rows: 0         # this many pre-training rows fill the replay buffer before the online phase (rehearsal: the online epochs adapt without forgetting the pre-training prior; 0 = none)
  pretrain_rollouts: 0      # DAgger-style rounds after that: the pre-trained tracker runs its own closed loop on pretrain_scenes new scenes (seeds after the pre-training ones), their rows (its own priors, labels the assigned truth) join the set, pretrain_epochs more epochs (0 = none)

ddpm_plus:                  # the per-target conditional DDPM on the rows of plus (rfstudy.models.ddpm.Denoiser with classifier-free guidance)
  hidden: 128               # Denoiser base width (rfstudy.models.ddpm.Denoiser on one target: state 3, conditioner 8 or 3)
  n_levels: 2               # Denoiser depth
  time_embed_dim: 64        # sinusoidal time-embedding size
  n_steps: 50               # T_d of this model
  tau_start: 1.0e-4         # linear variance schedule
  tau_end: 0.2              # far above the paper's 1e-2 so that alpha_bar_T = 0.007 at T_d = 50 and sampling can start from N(0, I) (tuned on seed 100: 6.9 vs 9.6 deg with 0.05)
  sigma: beta               # reverse-step variance: beta | posterior
  n_samples: 32             # K draws per target
  point: median             # BEYOND THE PAPER (tuned on seeds 100-104, docs/decisions.md, "The point of the K samples"): the point the metrics score, per target: median = the K samples' median angle and median distance | mean = their mean (Prediction.point(), the paper's ddpm); the beams use the samples either way (beams.score_over)
  guidance_weight: 0.0      # w of eq:ddpm_score (swept in notebook 07)
  p_drop: 0.1               # conditioner-drop probability in training (classifier-free guidance)
  lr: 1.0e-3
  epochs_per_block: 1       # online epochs over the replay buffer in each training block
  buffer_size: 4096         # replay buffer of per-target rows (Q rows per block)
  batch_size: 256
  device: auto              # auto | cpu | cuda

cnn_plus:                   # the CNN regressor (rfstudy.models.cnn) on the same per-target rows as ddpm_plus (section plus)
  kernel_size: 3
  loss: mse                 # STUDY DECISION (docs/decisions.md, "The point of the K samples"): mse = the paper's CNN loss, a regression for the conditional mean | l1 = for the conditional median per coordinate (the counterpart of ddpm_plus.point: median)
  lr: 1.0e-3
  epochs_per_block: 1
  buffer_size: 4096
  batch_size: 256
  device: auto

run:
  methods: [ddpm, cnn, kf, music, esprit]   # trackers driven by the one closed-loop runner
  extra_methods: [stonesoup_gnn, stonesoup_jpda]   # BEYOND THE PAPER: further trackers of notebooks 05-07 (rfstudy.trackers.METHODS)
  beyond_methods: [ddpm_plus, cnn_plus]   # BEYOND THE PAPER: methods notebook 07 and the +100 dB regimes of notebook 06 add (not in 05, for the make-figures budget); validated against rfstudy.trackers.METHODS
  checkpoint_every: 250     # blocks between checkpoints
  keep_checkpoints: 2       # newest checkpoints kept per run
  torch_threads: 1          # STUDY DECISION (how, not what): torch threads per process (each Dask worker, each notebook kernel); a fixed count is part of the portable arithmetic (rfstudy.core.runtime: MKL's reproducible mode needs one), and one thread per process keeps two processes on 2 cores from stalling each other (30 online VAE updates 2.4 s with 1 thread, 20 s with 2 under other load); 0 = torch's default (one per core: the last digits of learned methods' numbers then depend on the machine)
  executor: dask            # STUDY DECISION (how, not what: never changes a number): dask = every run (method, Q, seed) a task on dask.distributed, one single-threaded worker process per core, tables bit-identical to sequential = one run after the other in this process
  scheduler: ""             # address of a running Dask scheduler (tcp://host:8786) to use instead of a LocalCluster; "" = the RFSTUDY_SCHEDULER environment variable (set by `regenerate`), else a LocalCluster started by this process
  workers: 0                # LocalCluster worker processes (1 thread each); 0 = one per core

sweep:                      # notebook 06, the sensing-regime map (beyond the paper): every method at Q = scene.n_targets over (offset x clutter)
  offsets_db: [0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0]   # STUDY DECISION: system.reflectivity_offset_db of the regimes (absolute values) for the methods of sweep.fine_methods
  coarse_offsets_db: [0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0]   # STUDY DECISION: the offsets at which every other (costly) method runs; the paper profile runs all methods everywhere
  fine_methods: [kf, music, esprit]   # STUDY DECISION: the cheap methods that run at every offset of sweep.offsets_db (any other method, a new one included, runs at sweep.coarse_offsets_db)
  clutter_methods: [music_clutter]   # BEYOND THE PAPER (chosen over esprit_clutter on the tuning seeds, docs/decisions.md): clutter-aware estimators (rfstudy.trackers.METHODS) that run at every offset of sweep.offsets_db in the regimes with clutter only (without clutter they only lose the targets of near-zero Doppler, and the budget)
  clutter_dbm: [-55.0, -200.0]   # STUDY DECISION: clutter.total_power_dbm of the regimes; the paper's -55 dBm and -200 dBm (110 dB below the noise: "no clutter", as in notebook 05's no-clutter study)
  crb_every: 1              # STUDY DECISION: the CRBs are computed on every crb_every-th inference block (cost: about 5 ms per block with 100 clutter patches at the paper's array)
  detection_tol_deg: 2.0    # STUDY DECISION: per-target view, a target counts as detected when some estimate lies within this angle

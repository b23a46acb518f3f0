# CI profile: tiny sizes so every notebook executes in well under a minute. Inherits params/paper.yaml.
inherit: paper
profile: ci
seeds: [0]
system:
  n_tx: 16
  n_rx: 16
  n_slots: 16
  n_blocks: 24
  n_train_blocks: 12
  codebook_size: 16
  n_beams: 4
scene:
  n_targets: 3
  q_values: [3]
clutter:
  n_patches: 20
vae:
  latent_dim: 16
  hidden: 32
  epochs_per_block: 1
  buffer_size: 32
  batch_size: 16
ddpm:
  hidden: 32
  n_steps: 10
  n_samples: 8
  epochs_per_block: 1
  buffer_size: 64
  batch_size: 32
  time_embed_dim: 16
cnn:
  epochs_per_block: 1
  buffer_size: 64
  batch_size: 32
plus:
  pretrain_scenes: 2
  pretrain_blocks: 24
  pretrain_epochs: 2
ddpm_plus:
  hidden: 32
  time_embed_dim: 16
  n_steps: 10
  n_samples: 8
  buffer_size: 256
  batch_size: 64
cnn_plus:
  buffer_size: 256
  batch_size: 64
doa:
  music_grid: 512
run:
  checkpoint_every: 8
sweep:
  offsets_db: [0.0, 100.0]
  coarse_offsets_db: [100.0]

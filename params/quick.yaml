# Quick profile: every figure of notebooks 01-07 on a 2-core CPU in minutes. Inherits params/paper.yaml.
inherit: paper
profile: quick
seeds: [0, 1]
system:
  n_blocks: 300
  n_train_blocks: 150
scene:
  q_values: [3, 9]
vae:
  epochs_per_block: 2
ddpm:
  hidden: 128
  n_steps: 50
  n_samples: 32
  epochs_per_block: 2
  buffer_size: 1024
cnn:
  epochs_per_block: 2
  buffer_size: 1024
run:
  checkpoint_every: 50
plus:                       # notebook 07 within the make-figures budget: pre-training on 2 scenes x 300 blocks, 5 epochs (paper profile: 10 scenes, 10 epochs)
  pretrain_scenes: 2
  pretrain_epochs: 5
sweep:                      # cheap methods on the whole offset grid, every other method at +100 dB only (notebook 06 fits the make-figures budget)
  coarse_offsets_db: [100.0]
  crb_every: 2

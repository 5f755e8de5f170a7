# Joint baseline with the action input (`cvo train config/train_joint.yaml --out runs/joint`):
# every training apartment at once, shuffled. Sized for a 2-core CPU: 10 simulated apartments
# at the simulator's 341x192 (generator 2, a style drawn per apartment; 8 in the sequence, 2
# held out; made on first use, about 11 minutes on 2 cores, 1.4 GB compressed), trained at
# 128x72. Few optimiser steps fit here, so the learning rate is higher than the paper's 2e-4
# and decays (cosine). About 70 minutes on 2 cores (230 to 290 s an epoch).
# The model shipped before the warped input (train_joint_warped.yaml) was this run's model.pt.
name: joint
data:
  path: data/sim11_g2
  apartments: 10
  frames_per_apartment: 3000
  seed: 11
  width: 341
  height: 192
  held_out: 2
  noise: true
  compressed: true
model:
  width: 128
  height: 72
  action: channel
  backbone: resnet18
train:
  lr: 5.0e-4
  lr_schedule: cosine
  batch_size: 32
  epochs: 15
  patience: 15
  seed: 0
  threads: 2
  augment: false
  eval_batch_size: 64

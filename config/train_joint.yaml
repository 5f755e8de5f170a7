# Joint baseline (`cvo train config/train_joint.yaml --out runs/joint_channel`; add
# `--action none` for the model without the action input): every training apartment at once,
# shuffled. Sized for a 2-core CPU: 10 simulated apartments at the
# simulator's 341x192 (8 in the sequence, 2 held out), trained at 128x72. Few optimiser steps
# fit here, so the learning rate is higher than the paper's 2e-4 and decays (cosine).
name: joint
data:
  path: data/sim7
  apartments: 10
  frames_per_apartment: 600
  seed: 7
  width: 341
  height: 192
  held_out: 2
  noise: true
model:
  width: 128
  height: 72
  action: channel
  backbone: resnet18
train:
  lr: 5.0e-4
  lr_schedule: cosine
  batch_size: 32
  epochs: 10
  patience: 10
  seed: 0
  threads: 1
  augment: false
  eval_batch_size: 64

# config/train_joint_warped_mixture.yaml with a second stage (`cvo train
# config/train_joint_warped_refined.yaml --out runs/joint_warped_refined --in-memory`): without the
# action, the mixture chooses the step and hands it, as if commanded, to a warped network with the
# action channel, which corrects it (model.refine; in training it is handed the step nearest the
# true displacement). One network, never given the action, with twice the weights and compute per
# pair of the model with the action. Same data, budget and seed. Measured (test splits, x 1e-3,
# `bench/choose_step.py runs/joint_warped_refined/model.pt`): 5.72 on the training apartments
# (0.57x dead reckoning), 5.22 held out (0.54x); about 66 minutes alone on 2 cores.
name: joint_warped_refined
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
  action: none
  backbone: resnet18
  input: warped
  dropout: 0.0
  mixture: true
  refine: true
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

# config/train_joint_warped_noaction.yaml with the mixture (`cvo train
# config/train_joint_warped_mixture.yaml --out runs/joint_warped_mixture --in-memory`): without the
# action, three scores choose among the steps (forward, left, right), learned by a cross-entropy
# against the step nearest each true displacement, plus a correction to their mix. Same data,
# budget and seed. Measured (test splits, x 1e-3): the model alone 10.28 on the training
# apartments (1.02x dead reckoning), 10.49 held out; its choice is right on 99.4 % and 99.1 % of
# the pairs, and the shipped model with the action, told the chosen step, scores 5.39 (0.54x) and
# 5.28 (0.55x) without the action ever given (`bench/choose_step.py`). About 37 minutes alone on
# 2 cores.
name: joint_warped_mixture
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

# config/train_joint_warped.yaml without the action input (`cvo train
# config/train_joint_warped_noaction.yaml --out runs/joint_warped_noaction`): not knowing the
# commanded step, the network sees frame k-1 re-projected by each step the robot can be
# commanded (forward, left, right), so that it can tell which one the frames agree with and then
# measure what is left of it. Same data, budget and seed as the joint baseline; no dropout, as
# there. Measured (test splits, x 1e-3): 9.51 on the training apartments (0.95x dead reckoning's
# 10.06), 9.42 held out (0.98x of 9.64); with dropout 0.2, 10.12 and 12.29. About 75 minutes
# with one thread beside another run. config/train_joint_warped_mixture.yaml chooses the step
# instead (model.mixture).
name: joint_warped_noaction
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

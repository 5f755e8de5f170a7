# A joint run small enough for the tests (seconds on one core): 2 apartments of 160 frames at
# 48x24 (40 had left no training episode), trained at 32x16 for 2 epochs. Tests point data.path
# at a temporary folder.
name: joint_tiny
data:
  path: data/tiny
  apartments: 2
  frames_per_apartment: 160
  seed: 3
  width: 48
  height: 24
model:
  width: 32
  height: 16
  action: channel
train:
  batch_size: 16
  epochs: 2
  patience: 2
  threads: 1

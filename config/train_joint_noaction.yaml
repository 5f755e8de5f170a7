# The joint model without the action input, started from the action-channel model with its
# action plane's input weights dropped (the rest of the encoder and the head kept), one cosine
# cycle with the mirror / frame-swap augmentations on:
#   cvo train config/train_joint_noaction.yaml --init runs/joint_channel_30/model.pt \
#     --drop-action-plane --out runs/joint_none_fromch
# Measured (sim7, 8 apartments, test splits, x 1e-3): 16.40 against the action prior's 13.12:
# better than 40 epochs from scratch (19.67), still above the prior.
name: joint_noaction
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
  action: none
  backbone: resnet18
train:
  lr: 3.0e-4
  lr_schedule: cosine
  batch_size: 32
  epochs: 45
  patience: 50
  seed: 0
  threads: 2
  augment: true
  eval_batch_size: 64

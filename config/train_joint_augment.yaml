# As train_joint.yaml with the mirror / frame-swap augmentations on: the cycles after the third
# of the model without the action input (`--action none --init PREVIOUS/model.pt`).
name: joint_augment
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
  augment: true
  eval_batch_size: 64

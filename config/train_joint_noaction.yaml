# The joint model without the action input, on the same data as train_joint.yaml. It starts
# from an action-channel model with the action plane's input weights dropped (the rest of the
# encoder and the head kept), then cosine cycles with the mirror / frame-swap augmentations on,
# 250 to 550 s an epoch on 2 cores:
#   cvo train config/train_joint_noaction.yaml --init runs/joint/model.pt \
#     --drop-action-plane --epochs 4 --out runs/joint_noaction
# Measured (test splits, x 1e-3, dead reckoning 10.06): 12.81 after 4 epochs from the shipped
# generator-2 model (validation 30.9 after the first epoch: dropping the plane costs this model
# more than generator 1's, whose twin reached 9.71 after 25 + 15 epochs).
name: joint_noaction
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
train:
  lr: 3.0e-4
  lr_schedule: cosine
  batch_size: 32
  epochs: 25
  patience: 50
  seed: 0
  threads: 2
  augment: true
  eval_batch_size: 64

# The joint model without the action input, on the same data as train_joint.yaml. It starts
# from an action-channel model with the action plane's input weights dropped (the rest of the
# encoder and the head kept), then cosine cycles with the mirror / frame-swap augmentations on,
# about 22 minutes per 25 epochs on 2 cores:
#   cvo train config/train_joint_noaction.yaml --init cvo_ros/data/pretrained.pt \
#     --drop-action-plane --out runs/joint_noaction
#   cvo train config/train_joint_noaction.yaml --init runs/joint_noaction/model.pt \
#     --epochs 15 --out runs/joint_noaction_2
# Measured (test splits, x 1e-3, dead reckoning 10.06): 10.06 after the first cycle, 9.71 after
# the second; the same first cycle from the earlier seed-7 action model reached 8.34. Runs
# differ by a few gross errors on turns (read as no rotation or as the other direction).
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

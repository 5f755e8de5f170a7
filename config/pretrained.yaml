# The shipped pretrained checkpoint cvo_ros/data/pretrained.pt (the live demo starts from it):
# `cvo train config/pretrained.yaml --out runs/p10`, then
# `cvo train config/pretrained.yaml --init runs/p10/model.pt --out runs/p20` (and so on: each run
# is one cosine cycle of 10 epochs), then the weights re-saved as float16
# (cvo_ros.model.save_checkpoint(..., half=True)); the checkpoint's meta (made_by) says how
# many cycles. Simulated apartments of seed 7 (the demo bags use seed 2026), 341x192 frames
# resized to the model's 128x72, action channel.
name: pretrained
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

# config/train_joint.yaml with the warped input (`cvo train config/train_joint_warped.yaml
# --out runs/joint_warped`): the network also sees frame k-1 re-projected into frame k's view by
# the commanded step (through frame k's depth), so that it measures what the step did
# differently (a few pixels) instead of the whole step (a turn moves the image by about a third
# of its width), and outputs that difference (the network adds the commanded step). Same data,
# budget and seed as the joint baseline; the camera comes from the data. No dropout: at this
# budget the model is still under-fitted when the schedule ends (its training loss, dropout on,
# stayed above its validation loss); with dropout, the same run stayed at dead reckoning's
# validation loss for its first three epochs. About 35 minutes alone on 2 cores (60 with one
# thread, beside another run). The shipped cvo_ros/data/pretrained.pt is this run's model.pt, calibrated
# by `cvo calibrate` on data/calib5 and saved with --half (see the README).
name: joint_warped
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
  action: channel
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

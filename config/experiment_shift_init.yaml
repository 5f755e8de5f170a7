# The style-shift sequence of experiment_shift.yaml (same seed, styles and apartments), rendered
# at the simulator's 341 x 192 and learned at the shipped model's 128 x 72, every model starting
# from the shipped checkpoint (model.init; a warped-input model with the action, so the runs
# are too: its stem takes no frames-only input, and --no-action is refused):
#   cvo continual config/experiment_shift_init.yaml --strategy naive --action channel --out runs/shift_init/naive
#   cvo continual config/experiment_shift_init.yaml --strategy replay --memory 160 --action channel \
#       --out runs/shift_init/replay
# About 4 and 6 minutes of training, the two run at once on an idle 2-core CPU, plus scratch
# models and the data set on first use.
# Measured from the model shipped before (frames input, the action plane; x 1e-3): naive BWT
# +0.64, FR 0.4 %, Final 7.92; replay 160 BWT +0.34, Final 7.93; dead reckoning 10.83. A few
# hundred pairs per apartment move a trained model too little to forget.
# From the warped model shipped now: naive BWT -0.82 and -1.11 (FR 18 %, 27 %) after apartments 2
# and 3, at the end BWT +0.30, FR 7.4 %, Final 3.09; replay 160 BWT +0.35, FR 0 %, Final 2.93.
name: shift_init
data:
  path: data/sim_shift341         # made by the simulator (seed and styles below) when missing
  apartments: 6
  frames_per_apartment: 400      # ~10 episodes: ~310 train, ~40 val, ~50 test pairs (by episode)
  seed: 12
  width: 341
  height: 192
  held_out: 0
  noise: true
  compressed: true
  styles: scandi,classic,industrial  # in blocks: apartments 1-2, 3-4, 5-6
  motion: discrete
model:
  width: 128
  height: 72
  init: cvo_ros/data/pretrained.pt
  input: warped                  # the shipped model's
  action: channel                # the shipped model's (--action / --no-action override)
  dropout: 0.0
  backbone: resnet18
train:
  lr: 2.0e-4                     # the paper's: finetuning a trained model
  batch_size: 32
  epochs: 8
  patience: 3
  seed: 0
  threads: 1                     # the machine is shared
  eval_batch_size: 128
strategy:
  name: naive                    # naive | ewc | lwf | replay | derpp | joint (--strategy overrides)
  ewc_lambda: 0.25
  lwf_alpha: 0.5
  memory: 160                    # DER++ (and replay without --memory): ~50 % of an apartment's ~315 train pairs
  derpp_alpha: 0.5
  derpp_beta: 0.5
  options:
    replay_sizes: [32, 160, 320]  # --suite: ~10 / 50 / 100 % of an apartment, as the paper's 1024 / 5120 / 13888
    batch_size: 32               # joint at batch 32, as experiment_small
scratch: true

# The style-shift sequence of experiment_shift.yaml (same seed, styles and layouts), rendered
# at the simulator's 341 x 192 and learned at the shipped model's 128 x 72, every model starting
# from the shipped checkpoint (model.init; a warped-input model with the action, so the runs
# are too: its stem takes no frames-only input, and --no-action is refused):
#   cvo continual config/experiment_shift_init.yaml --strategy naive --action channel --out runs/shift_init/naive
#   cvo continual config/experiment_shift_init.yaml --strategy replay --action channel --out runs/shift_init/replay
# About 12 minutes each, the two run at once on an idle 2-core CPU (scratch models included),
# plus the data set on first use (about a minute).
# 1000 frames an apartment, not experiment_shift's 400: with 25-65 test pairs an apartment the
# 400-frame sequence's BWT moved by a few 1e-4 between neighbouring experiences either way
# (naive -0.82, -1.11, +0.88, +0.23, +0.30), about the size of the effect it measures; here each
# test split has 104-145 pairs.
# Measured (x 1e-3, train.seed 0 / 1, i.e. --seed 1): naive ends at BWT -0.73 / -0.62, FR 24.7 / 20.6 %, Final
# 3.89 / 3.58; replay of 390 pairs (half an apartment) at BWT -0.15 / +0.05, FR 9.9 / 4.5 %, Final
# 3.15 / 2.87 (seed 1 at e97e843, replay's memory drawn with the run's seed). The shipped model before any of it: 2.30, the mean of the apartments' test losses
# (`cvo eval cvo_ros/data/pretrained.pt data/sim_shift_init --modes learned`; dead reckoning
# 9.98): a few hundred steps at the paper's finetuning lr move it off its optimum for these
# apartments, and each later block moves it further from the earlier ones.
name: shift_init
data:
  path: data/sim_shift_init      # made by the simulator (seed and styles below) when missing
  apartments: 6
  frames_per_apartment: 1000     # ~25 episodes: ~800 train, ~55 val, ~125 test pairs (by episode)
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
  memory: 390                    # DER++ (and replay without --memory): ~50 % of an apartment's ~800 train pairs
  derpp_alpha: 0.5
  derpp_beta: 0.5
  options:
    replay_sizes: [80, 390, 800]  # --suite: ~10 / 50 / 100 % of an apartment, as the paper's 1024 / 5120 / 13888
    batch_size: 32               # joint at batch 32, as experiment_small
scratch: true

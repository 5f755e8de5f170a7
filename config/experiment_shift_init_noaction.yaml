# experiment_shift_init.yaml without the action input: the same sequence and data set (it is
# made once for both), every model starting from the refining network without the action
# (model.mixture and model.refine), which this repository does not ship (34 MB): train it first
# (about 65 minutes on 2 cores):
#   cvo train config/train_joint_warped_refined.yaml --out runs/joint_warped_refined --in-memory
#   cvo continual config/experiment_shift_init_noaction.yaml --strategy naive --out runs/shift_init_noaction/naive
#   cvo continual config/experiment_shift_init_noaction.yaml --strategy replay --out runs/shift_init_noaction/replay
# About 30 minutes each, the two run at once on an idle 2-core CPU (twice the compute a pair of
# the model with the action). Measured (x 1e-3), seeds 0 and 1 (--seed 1): naive BWT +0.70 and
# -2.84, replay -4.40 and +3.39 (seed 1 before e97e843, which gave replay the run's seed: it had
# replayed seed 0's memory); a few wrong step choices swing each apartment's test loss by
# more than the forgetting, so two seeds do not show it (README, the style-shift study).
name: shift_init_noaction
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
  init: runs/joint_warped_refined/model.pt  # cvo train config/train_joint_warped_refined.yaml --out runs/joint_warped_refined
  input: warped                  # the refining network's: it is never given the action
  action: none
  mixture: true
  refine: true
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

# experiment_small.yaml learning from geometric labels: the same budget, on apartments rendered
# at 192 x 108 so that the frames can be aligned (the network still sees 96 x 54). Compare with
# the same configuration learned from the poses:
#   cvo continual config/experiment_small_geometric.yaml --out runs/small_geo
#   cvo continual config/experiment_small_geometric.yaml --out runs/small_geo_gt --supervision ground_truth
#   cvo continual compare runs/small_geo_gt runs/small_geo
#
# What follows is experiment_small.yaml's own description. Small continual experiment sized for
# a 2-core CPU: every strategy with and without the action input in about 20-30 minutes in all:
#   cvo continual config/experiment_small.yaml --out runs/small --suite
# (or one `cvo continual ... --strategy NAME [--memory N] [--action]` per run). Reduced from
# the paper: 6 apartments instead of 72, ~315 training pairs each instead of 13,888,
# 96 x 54 images instead of 341 x 192, 8 epochs (patience 3) instead of 40 (patience 6),
# learning rate 1e-3 instead of 2e-4 (without the action input, 2e-4 barely moves off the
# zero-motion loss in the ~80 steps per apartment this budget allows);
# joint at batch 32 (see options); everything else as in the paper.
name: small_geometric
data:
  path: data/sim_small_192       # made by the simulator (seed below) when missing
  apartments: 6
  frames_per_apartment: 400      # ~10 episodes: ~310 train, ~40 val, ~50 test pairs (by episode)
  seed: 7
  width: 192                     # rendered at twice the model's resolution: enough pixels to align
  height: 108
  held_out: 0
  noise: true
model:
  width: 96
  height: 54
  action: none                   # none | channel | embedding (--action / --no-action override)
  backbone: resnet18
train:
  lr: 1.0e-3                     # 5x the paper's: a few hundred steps per apartment here
  batch_size: 32
  epochs: 8
  patience: 3
  seed: 0
  supervision: geometric         # the verified alignments of the pairs (--supervision ground_truth: the poses)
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
    batch_size: 32               # joint: the paper's 128 would give joint 4x fewer steps than one
                                 # sequential run here, too few to learn (147e-3, near zero motion)
scratch: true

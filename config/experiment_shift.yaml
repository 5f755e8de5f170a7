# Style-shift continual experiment: config/experiment_small.yaml's budget (6 apartments,
# ~315 training pairs each at 96 x 54, 8 epochs, patience 3: every strategy with and without
# the action input in about 20-30 minutes in all on a 2-core CPU), on apartments whose look
# shifts in blocks: two scandi apartments (light plaster and oak, cool daylight), then two
# classic (patterned wallpaper, dark parquet, rugs, warm dim light), then two industrial
# (concrete and brick, tiles, neutral light). Layouts are drawn as for any data set; only the
# look changes between blocks, so forgetting across a block boundary is forgetting of a look.
#   cvo continual config/experiment_shift.yaml --out runs/shift --suite
# (or one `cvo continual ... --strategy NAME [--memory N] [--action]` per run). The data set
# (data/sim_shift, made by the simulator on first use, about a minute on 2 cores) is also
#   cvo sim --apartments 6 --frames-per-apartment 400 --seed 12 --width 96 --height 54 \
#           --styles scandi,classic,industrial --out data/sim_shift
name: shift
data:
  path: data/sim_shift           # made by the simulator (seed and styles below) when missing
  apartments: 6
  frames_per_apartment: 400      # ~10 episodes: ~310 train, ~40 val, ~50 test pairs (by episode)
  seed: 12
  width: 96                      # rendered at the model's resolution
  height: 54
  held_out: 0
  noise: true
  styles: scandi,classic,industrial  # in blocks: apartments 1-2, 3-4, 5-6
  motion: discrete
model:
  width: 96
  height: 54
  action: none                   # none | channel | embedding (--action / --no-action override)
  backbone: resnet18
train:
  lr: 1.0e-3                     # as experiment_small: a few hundred steps per apartment here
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

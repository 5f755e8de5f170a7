# Tiny continual experiment: seconds on 2 CPU cores, for the tests. Not a result.
name: tiny
data:
  path: data/sim_tiny            # made by the simulator (seed below) when missing
  apartments: 3
  frames_per_apartment: 160      # ~4 episodes per apartment: enough for train / val / test
  seed: 1
  width: 64                      # rendered at the model's resolution: nothing to resize
  height: 32
  held_out: 0
  noise: true
model:
  width: 64
  height: 32
  action: none                   # none | channel | embedding (--action / --no-action override)
  backbone: resnet18
train:
  lr: 2.0e-4
  batch_size: 16
  epochs: 2
  patience: 6
  seed: 0
  threads: 1
  eval_batch_size: 64
strategy:
  name: naive                    # naive | ewc | lwf | replay | derpp | joint (--strategy overrides)
  ewc_lambda: 0.25
  lwf_alpha: 0.5
  memory: 0.5                    # replay / DER++: half an apartment
  derpp_alpha: 0.5
  derpp_beta: 0.5
  options:
    batch_size: 32               # joint only
scratch: true

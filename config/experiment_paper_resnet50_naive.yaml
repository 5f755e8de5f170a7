# The paper's ResNet-50 run: naive, action input: none. As experiment_paper.yaml otherwise.
# The paper found the deeper backbone changes nothing (facts.md).
# Streamed from shards and run on several GPUs as experiment_paper.yaml says (torchrun).
name: paper_resnet50_naive
data:
  path: data/sim_paper
  apartments: 72
  frames_per_apartment: 17000    # ~13,888 train, ~1,024 val, ~2,048 test pairs per apartment
  seed: 2024
  width: 341
  height: 192
  held_out: 0
  noise: true
model:
  width: 341
  height: 192
  action: none
  backbone: resnet50
train:
  lr: 2.0e-4
  batch_size: 32
  epochs: 40
  patience: 6
  seed: 0
  threads: null
  eval_batch_size: 256
  device: cuda
strategy:
  name: naive
  ewc_lambda: 0.25
  lwf_alpha: 0.5
  memory: 1024                   # replay sizes of the paper: 1024, 5120, 13888
  derpp_alpha: 0.5
  derpp_beta: 0.5
  options:
    batch_size: 128              # joint
    epochs: 40                   # joint
    patience: 40                 # joint: no early stopping
scratch: true

# learner_node parameters: every key, with its default.
#   learner_node --ros-args --params-file config/learner.yaml [-p state_dir:=/var/lib/cvo]
learner_node:
  ros__parameters:
    checkpoint: ""            # starting model; "" = the shipped pretrained checkpoint
    state_dir: learner_state  # stored samples, learner state, exported checkpoints (resumed on restart)
    width: 0                  # model resolution; 0 = the checkpoint's (a different value is an error)
    height: 0
    val_fraction: 0.06        # share of an apartment's pairs, by whole episodes, for early stopping
    test_fraction: 0.12       # ... held out, never trained on: the forgetting measurements
    # The most pairs (with ground truth) one apartment gives to learning, before the split; a
    # longer apartment gives a seeded random subset. It bounds the learner's memory: at most
    # 2 frames per pair, stored at the model resolution as uint8 RGB + uint16 mm (5 bytes a
    # pixel: 46 kB a frame at 128 x 72, so 10000 pairs hold at most 0.9 GB). 0 = every pair.
    max_pairs: 10000
    compressed: false         # true: subscribe to the compressed image topics
    pair_all: false
    max_invalid_depth: 0.5
    diagnostics_period: 1.0
    # train and strategy: the sections of an experiment configuration (cvo continual), every key.
    # A restart must give the values its state_dir was trained with (threads, device and
    # eval_batch_size may change); all parameters are read-only once the node runs.
    train:
      lr: 0.0002
      batch_size: 16
      epochs: 5               # per apartment (early stopping on its validation episodes)
      patience: 2
      seed: 0                 # batch order; also splits each apartment's episodes
      threads: 1              # torch threads of the training worker; 0 = torch's default
      augment: false
      eval_batch_size: 16
      device: cpu
      lr_schedule: constant   # constant | cosine
      keep_initial: true      # an update that does not beat the model in force on validation is not published
      max_steps: 0            # optimiser steps per apartment at most; 0 = no limit (epochs and early stopping decide)
      supervision: ground_truth  # ground_truth (needs the pose topic) | geometric (the frames' verified alignments) | auto
    strategy:
      name: naive             # naive | ewc | lwf | replay | derpp
      ewc_lambda: 0.25
      lwf_alpha: 0.5
      memory: 0.0             # replay / DER++ memory: a count (>= 1) or a fraction of an apartment (< 1)
      derpp_alpha: 0.5
      derpp_beta: 0.5
      options: "{}"           # a YAML mapping, e.g. "{replay_batch: 8, fisher_batches: 4}"
    topics:
      rgb: rgb/image
      rgb_compressed: rgb/image/compressed
      depth: depth/image
      depth_compressed: depth/image/compressedDepth
      camera_info: rgb/camera_info
      action: action
      pose: ground_truth/pose
      scene: cvo/scene_change
      collision: sim/collision
      displacement: cvo/displacement
      odom: odom
      model_updated: cvo/model_updated

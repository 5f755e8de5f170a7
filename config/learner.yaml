# learner_node parameters: every key, with its default.
#   learner_node --ros-args --params-file config/learner.yaml [-p state_dir:=/var/lib/cvo]
learner_node:
  ros__parameters:
    checkpoint: ""            # starting model; "" = the shipped pretrained checkpoint
    state_dir: learner_state  # stored samples, learner state, exported checkpoints (resumed on restart)
    strategy: naive           # naive | ewc | lwf | replay | derpp
    epochs: 5                 # per apartment (early stopping on its validation episodes)
    patience: 2
    keep_initial: true        # an update that does not beat the current model on validation is not published
    batch_size: 16
    lr: 0.0002
    memory: 0.0               # replay / DER++ memory: a count (>= 1) or a fraction of an apartment (< 1)
    threads: 1                # torch threads of the training worker
    width: 0                  # model resolution; 0 = the checkpoint's (a different value is an error)
    height: 0
    val_fraction: 0.06        # share of an apartment's pairs, by whole episodes, for early stopping
    test_fraction: 0.12       # ... held out, never trained on: the forgetting measurements
    seed: 0
    compressed: false         # true: subscribe to the compressed image topics
    pair_all: false
    max_invalid_depth: 0.5
    diagnostics_period: 1.0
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

# vo_node parameters: every key, with its default.
#   vo_node --ros-args --params-file config/vo.yaml [-p checkpoint:=model.pt]
vo_node:
  ros__parameters:
    checkpoint: ""            # "" = the shipped pretrained checkpoint (cvo_ros/data/pretrained.pt)
    mode: hybrid              # learned: the network alone | hybrid: network -> RGB-D alignment -> verification
                              # | geometric: the alignment from the action's expected motion, no network
    model_dir: ""             # model updates load only from here; "" = learner_state/checkpoints (the learner's default)
    images: both              # camera transports: both (each camera read from the first to arrive) | raw | compressed
    pair_all: false           # true: pair every consecutive frame (streams without action commands)
    threads: 1                # torch threads of the inference thread
    align_thread: true        # hybrid: the alignment from the action's expected motion runs on a second thread
                              # during the forward pass (the same estimates, sooner on two cores)
    switch_interval: 0.0005   # seconds: the process's GIL switch interval (Python's default 0.005); shorter keeps
                              # the estimate from waiting up to that long behind the executor thread's Python
    covariance_scale: 1.0     # scales every published covariance (the estimator's own, calibrated per pair)
    max_queue: 100            # pairs waiting for inference; beyond it the oldest is dropped (and counted)
    max_invalid_depth: 0.5    # a depth image with a larger share of invalid (NaN) pixels is rejected
    diagnostics_period: 1.0   # seconds between /diagnostics messages
    odom_frame: odom
    base_frame: base_link
    record: ""                # a new bag folder: the node writes odom, cvo/displacement, /diagnostics, the model updates
                              # it hears and the ground truth it sees there (mcap, zstd: Foxglove, evo); "" = off
    topics:                   # names are also remappable with --ros-args -r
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

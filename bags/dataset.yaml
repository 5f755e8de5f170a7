generator: cvo_ros.sim 2 (procedural apartments and textures, styles, MuJoCo); sensor
  noise on, actuation noise on, discrete motion
seed: 2026
width: 341
height: 192
held_out: []
apartments:
- id: apt_000_s2026
  bag: apt_000_s2026
  episodes: 7
  frames: 150
  style: scandi
  split:
    train:
    - 0
    - 1
    - 2
    - 5
    - 6
    val:
    - 4
    test:
    - 3
  stats:
    forward:
      steps: 75
      collisions: 3
    left:
      steps: 29
      collisions: 3
    right:
      steps: 39
      collisions: 0
    total:
      steps: 143
      collisions: 6
- id: apt_001_s2026
  bag: apt_001_s2026
  episodes: 4
  frames: 150
  style: classic
  split:
    train:
    - 1
    - 3
    val:
    - 2
    test:
    - 0
  stats:
    forward:
      steps: 71
      collisions: 5
    left:
      steps: 40
      collisions: 1
    right:
      steps: 35
      collisions: 1
    total:
      steps: 146
      collisions: 7
- id: apt_002_s2026
  bag: apt_002_s2026
  episodes: 4
  frames: 150
  style: industrial
  split:
    train:
    - 0
    - 2
    val:
    - 1
    test:
    - 3
  stats:
    forward:
      steps: 75
      collisions: 6
    left:
      steps: 42
      collisions: 1
    right:
      steps: 29
      collisions: 1
    total:
      steps: 146
      collisions: 8
- id: apt_003_s2026
  bag: apt_003_s2026
  episodes: 6
  frames: 150
  style: retro
  split:
    train:
    - 0
    - 1
    - 3
    - 5
    val:
    - 4
    test:
    - 2
  stats:
    forward:
      steps: 74
      collisions: 7
    left:
      steps: 39
      collisions: 5
    right:
      steps: 31
      collisions: 1
    total:
      steps: 144
      collisions: 13
statistics:
  forward:
    steps: 295
    share: 0.5095
    collisions: 21
    collision_rate: 0.0712
  left:
    steps: 150
    share: 0.2591
    collisions: 10
    collision_rate: 0.0667
  right:
    steps: 134
    share: 0.2314
    collisions: 3
    collision_rate: 0.0224
  total:
    steps: 579
    share: 1.0
    collisions: 34
    collision_rate: 0.0587
  frames: 600
  episodes: 21

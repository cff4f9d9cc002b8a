# bishtorch demo: the main job on the embedded default (procedural objects, CPU, no download).
defaults:
  - data: procedural
  - views: grid40
  - render: default
  - bank: default
  - bish: default
  - camera@scene.camera: astra_s
  - scan@scene.scan: default
  - _self_

holdout: null        # object name; null = the first object of the first category
out_dir: outputs/demo
device: cpu          # cpu | cuda | auto

# The scene part (DemoSceneCfg in bishtorch/cli/settings.py): two procedural objects that are not in the bank,
# scanned on the table, recorded (scan.mcap), fused, clustered and segmented against the bank of all objects.
scene:
  enabled: true
  objects: [cup, hammer]   # categories; object i has shape seed object_seed + i (the bank's seeds differ)
  object_seed: 1000
  placement_seed: 0
  noise_seed: 0
  camera_scale: 0.5        # Astra-S-like camera at 320 x 240 (same field of view); 1.0 = 640 x 480
  noise:                   # depth noise (NoiseCfg, bishtorch/scene/noise.py); null = noise-free frames
    enabled: true
  scan:
    poses_per_arc: 8       # the default path: two arcs of 8 poses (16; with 8 poses the cup's handle is barely seen)
    ik_starts: 4           # IK from fewer starts than the default 15 (same joints to 1e-5 rad, ~2x faster)
    ik_iters: 80
  grasp:                   # then the grasping task on the scene (DemoGraspCfg, bishtorch/cli/settings.py): grasp.png
    enabled: true
    category: cup
    part: handle
  pipeline:                # must equal `pipeline` of configs/scene.yaml (segment-scene reproduces the demo)
    fusion:
      voxel_size: 0.005
      pixel_stride: 2
      min_weight: 1
    clusters:
      th_plane: 0.02
      th_cl: 0.02
      min_cluster_size: 50
    view_filter:
      alpha_max: 0.5235987755982988   # pi / 6
      beta_max: 0.7853981633974483    # pi / 4
      r_min: 0.5
      r_max: 2.0
      occlusion: true

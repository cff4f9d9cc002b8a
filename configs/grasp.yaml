# bishtorch grasp REC.mcap category=jug part=handle: segment-scene's stages on a scan recording (configs/scene.yaml),
# then the part-based grasping task (bishtorch/task/grasping.py) from the last scan configuration (GraspCfg in
# bishtorch/cli/settings.py).
defaults:
  - scene
  - _self_

part: null           # the part to grasp (label name, e.g. handle); required, as is category
out: null            # null = outputs/grasp/<recording stem>
occupancy:           # the occupancy grid of the recording's depth frames (OccupancyCfg; as configs/trials.yaml)
  hi: [1.35, 0.5, 0.4]
  resolution: 0.02   # R_octree
  ray_stride: 4
task:                # TaskCfg (bishtorch/task/settings.py)
  max_grasps: 40
  candidates:
    num_samples: 60

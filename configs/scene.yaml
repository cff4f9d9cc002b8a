# bishtorch segment-scene REC.mcap: fuse a scan recording, cut out the objects, categorize and segment them with
# BiSH-PA (SegmentSceneCfg in bishtorch/cli/settings.py). The bank's data / views / render / bank / bish groups are
# those of the demo; `pipeline` must equal `scene.pipeline` of configs/demo.yaml to reproduce the demo's scene.
defaults:
  - data: procedural
  - views: grid40
  - render: default
  - bank: default
  - bish: default
  - _self_

category: null       # report the clusters of this category (most confident first); null = all clusters
out: null            # null = outputs/segment-scene/<recording stem>
device: cpu          # cpu | cuda | auto
bank_cache: null     # folder of cached image banks; null = <data.cache_dir or $BISHTORCH_CACHE or .cache>/banks
pose_tolerance_ns: 0 # a /tf transform or /joint_states message serves a frame within this time
progress: true
pipeline:            # SceneStagesCfg; unlisted keys take the dataclass defaults (add them with +key=value)
  fusion:            # TSDF fusion (FusionCfg)
    voxel_size: 0.005
    pixel_stride: 2
    min_weight: 1
  clusters:          # table plane + Euclidean clusters (ClusterCfg, paper Table I)
    th_plane: 0.02
    th_cl: 0.02
    min_cluster_size: 50
  view_filter:       # viewpoint-aware filter (ViewFilterCfg, paper Table I); null = every virtual view
    alpha_max: 0.5235987755982988   # pi / 6
    beta_max: 0.7853981633974483    # pi / 4
    r_min: 0.5
    r_max: 2.0
    occlusion: true

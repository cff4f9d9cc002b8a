# bishtorch trials: the paper's 24 part-based grasping trials in simulation (Sec. IV-B, Fig. 11-12, Table IV);
# TrialsCfg in bishtorch/eval/trials.py. Two procedural objects per scene (target + distractor), scanned once,
# 25/50/75/100 % prefixes of the scan path fused, grasp_task with the viewpoint-aware filter on and off, and the
# additions beyond the paper (variants); every planned grasp also checked in MuJoCo (physics column).
#   bishtorch trials                                            # 24 trials -> outputs/trials (resumable)
#   bishtorch trials max_trials=2 camera.width=160 camera.height=120 scan.poses_per_arc=3 out=/tmp/tr
defaults:
  - camera: astra_s
  - scan: default
  - _self_

out: outputs/trials
categories: [jug, cup, fourleg, hammer]
trials_per_category: 6
parts: {jug: handle, cup: handle, fourleg: head, hammer: handle}   # task part per category (label names)
fractions: [0.25, 0.5, 0.75, 1.0]
seed: 0
max_trials: null          # run only the first n trials
camera_scale: 1.0         # multiplies the camera resolution and focal lengths (0.5: 320 x 240, same field of view)
rd_root: outputs/rd_sim   # the bank: this simulated RD-like dataset minus the scene's objects (fallback: procedural)
rd_fraction: 1.0
image_size: 256           # BiSH-PA virtual image size (Pi1)
occupancy:
  hi: [1.35, 0.5, 0.4]
  resolution: 0.02        # R_octree
  ray_stride: 4
task:
  max_grasps: 40          # candidates tried by the motion planner, in score order (paper: until one works)
  candidates:
    num_samples: 60
variants: [filter, no_filter, ompl_budget, look_again, refine]   # the paper's pipeline (filter on / off), then
                          # + OMPL and a planning budget, + look-again views, + grasp refinement (cumulative)
paper_sampler: rrt        # sampling fallback of the paper's pipeline (the hand-written RRT-Connect)
plan_budget_s: 5.0        # planning budget per task from ompl_budget on [s]
plan_budget_clock: cpu    # its clock: cpu (this process's CPU time: the same search whatever else runs) | wall
plan_group: 8             # grasps planned together from ompl_budget on (one transit search to all their pre-grasps)
look_again:
  max_views: 2            # extra views at most
physics_decompose: coacd  # non-convex part components -> CoACD's convex pieces (cached); or hull
threads: 1
progress: true

# bishtorch rd-build: build the simulated RD-like dataset (bishtorch/task/rd_build.py; not the paper's real
# scans) into `out`: procedural objects scanned in simulation along the scan path, fused, cut out as labelled
# clouds at every completeness level, with the scan poses and the fused scene maps the viewpoint filter needs.
#   bishtorch rd-build                                  # 34 objects (10 jug, 7 hammer, 8 fourleg, 9 cup), ~7 min CPU
#   bishtorch rd-build out=/tmp/rd counts="{cup: 2, hammer: 2}" scan.poses_per_arc=3
defaults:
  - camera: astra_s
  - scan: default
  - _self_

out: outputs/rd_sim
counts: null              # {category: objects}; null = the paper's RD (jug 10, hammer 7, fourleg 8, cup 9)
seed: 0                   # object shapes, placement, noise
objects_per_scene: 1      # 1 (each object alone) or 2 (seeded pairs)
fractions: [0.25, 0.5, 0.75, 1.0]   # scan completeness levels (prefixes of the scan path)
scale: 1.0
keep: labelled            # labelled | cluster
threads: null             # torch / numba CPU threads; null = default
progress: true

# Labelled Princeton Segmentation Benchmark, all 19 categories (research-only data, read in place).
name: psb19
source: psb
categories: null
psb_root: null            # null = $BISHTORCH_PSB or ../shared/data/psb_labeled (folder or .tar.xz)
verify_checksums: true
surfels:
  method: vertices        # paper section IV: every vertex a surfel, vertex normal, radius 1 cm
  half_diagonal_m: 0.15   # PSB units are arbitrary: scale to a 30 cm bounding-box diagonal
  radius_m: 0.01
  radius_rule: fixed
cache_dir: null          # surfel cache; null = $BISHTORCH_CACHE or <repo>/.cache
packed: null             # a packed-clouds file instead of the meshes (points + labels: PointNet only; bishtorch.data.packed)
orientation: as_distributed   # as_distributed (paper) | pca (principal axes, points only; an extra row)

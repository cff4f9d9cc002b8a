# Procedural part-labelled objects of the paper's real-scan categories (no download).
name: procedural
source: procedural
categories: null          # null = jug, cup, hammer, fourleg
per_category: 4
seed: 0
surfels:
  method: sample          # area-weighted surface sampling
  num_points: 3000
  seed: 0
  half_diagonal_m: null   # procedural meshes are already in metres
  radius_rule: knn        # released code's rule: max(5 mm, half the largest tangential 5-NN distance)
  point_radius_m: 0.005
cache_dir: null          # surfel cache; null = $BISHTORCH_CACHE or <repo>/.cache
packed: null             # a packed-clouds file instead of the meshes (points + labels: PointNet only; bishtorch.data.packed)
orientation: as_distributed   # as_distributed (paper) | pca (principal axes, points only; an extra row)

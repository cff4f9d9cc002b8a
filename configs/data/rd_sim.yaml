# Simulated RD-like dataset (NOT the paper's real scans): procedural objects of the paper's RD composition
# (10 jug, 7 hammer, 8 fourleg, 9 cup) scanned in simulation, TSDF-fused and cut out as labelled clouds.
# Build it first: `bishtorch rd-build` (writes outputs/rd_sim). The surfel settings do not apply.
name: rd_sim
source: rd_sim
categories: null
rd_root: outputs/rd_sim
rd_fraction: 1.0          # scan completeness level of the clouds (0.25, 0.5, 0.75 or 1.0)
orientation: as_distributed   # as scanned (robot frame, placement yaw); pca: principal axes

"""Perception of a scanned scene (layer 3): TSDF fusion, the occupancy grid, table plane + Euclidean clusters and the
viewpoint-aware filter, with the scan-level stages of :mod:`bishtorch.perception.stages`."""

from bishtorch.perception.clusters import Cluster, ClusterCfg, Segmentation, euclidean_clusters, segment_tabletop
from bishtorch.perception.fusion import FusionCfg, fuse_frames
from bishtorch.perception.occupancy import OccupancyCfg, OccupancyGrid, build_occupancy
from bishtorch.perception.stages import cluster_cloud, extract_objects, fuse_scan
from bishtorch.perception.viewpoint_filter import ViewFilterCfg, ViewFilterResult, viewpoint_filter

__all__ = ["Cluster", "ClusterCfg", "FusionCfg", "OccupancyCfg", "OccupancyGrid", "Segmentation", "ViewFilterCfg",
           "ViewFilterResult", "build_occupancy", "cluster_cloud", "euclidean_clusters", "extract_objects",
           "fuse_frames", "fuse_scan", "segment_tabletop", "viewpoint_filter"]

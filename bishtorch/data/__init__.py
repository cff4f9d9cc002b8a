"""Labelled objects (layer 2): the datasets and their folds, the procedural objects, surfel clouds, the PSB and the
simulated RD-like dataset's loading."""

from bishtorch.data.dataset import DataCfg, Fold, ObjectDataset, stratified_folds, validation_split
from bishtorch.data.procedural import CATEGORIES, RD_PROPORTIONS, make_dataset, make_object
from bishtorch.data.rd_sim import RD_SIM_NAME, RDSimDataset, load_rd_clouds
from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels

__all__ = ["CATEGORIES", "DataCfg", "Fold", "ObjectDataset", "RDSimDataset", "RD_PROPORTIONS", "RD_SIM_NAME",
           "SurfelCfg", "load_rd_clouds", "make_dataset", "make_object", "mesh_to_surfels", "stratified_folds",
           "validation_split"]

"""Packed clouds (points + labels in one file, for machines the meshes cannot reach): read back within the
quantization error, same objects, labels and folds; a damaged file or other settings are named errors."""

import json

import numpy as np
import pytest
import torch

from bishtorch.data.dataset import DataCfg, ObjectDataset
from bishtorch.data.packed import PackedDataset, pack_dataset
from bishtorch.data.surfels import SurfelCfg
from bishtorch.errors import FileFormatError

CFG = DataCfg(categories=["cup", "hammer"], per_category=3,
              surfels=SurfelCfg(method="sample", num_points=400, half_diagonal_m=None, radius_rule="knn"))


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    ds = ObjectDataset.from_cfg(CFG)
    path = pack_dataset(ds, tmp_path_factory.mktemp("packed") / "clouds.npz", CFG.identity())
    return ds, path


def test_read_back(packed):
    ds, path = packed
    pk = ObjectDataset.from_cfg(DataCfg(**{**vars(CFG), "packed": str(path)}))
    assert isinstance(pk, PackedDataset) and len(pk) == len(ds) == 6
    assert (pk.names, pk.object_categories, pk.categories) == (ds.names, ds.object_categories, ds.categories)
    assert all(pk.label_names(c) == ds.label_names(c) for c in ds.categories)
    for a, b in zip(pk.folds(2, 0), ds.folds(2, 0), strict=True):
        assert np.array_equal(a.train, b.train) and np.array_equal(a.test, b.test)
    for i in range(len(ds)):
        c, p = ds.cloud(i), pk.cloud(i)
        extent = (c.points.max(0).values - c.points.min(0).values).double()
        err = (p.points.double() - c.points.double()).abs().max(0).values
        assert torch.all(err <= extent / 131070 + 1e-6)                # half a 16-bit step (+ float32 rounding)
        assert torch.equal(p.labels, c.labels) and p.category == c.category and p.name == c.name
        assert not p.normals.any() and not p.radii.any()                 # not stored: PointNet reads no normals


def test_damaged_or_other_settings(packed, tmp_path):
    _, path = packed
    with pytest.raises(FileFormatError, match="packed from other data settings .*per_category: 3 here, 4 asked"):
        ObjectDataset.from_cfg(DataCfg(**{**vars(CFG), "per_category": 4, "packed": str(path)}))
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = arrays["q"].copy()
    arrays["q"][0, 0] ^= 1                                              # one flipped bit
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(FileFormatError, match="do not match their checksum"):
        PackedDataset(bad)
    meta = json.loads(str(arrays["meta"]))
    np.savez(bad, **{**arrays, "meta": np.array(json.dumps({**meta, "format": 99}))})
    with pytest.raises(FileFormatError, match="format 99"):
        PackedDataset(bad)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match="not a packed-clouds file"):
        PackedDataset(tmp_path / "junk.npz")
    with pytest.raises(FileFormatError, match="no such packed-clouds file"):
        PackedDataset(tmp_path / "missing.npz")

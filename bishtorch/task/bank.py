"""The BiSH-PA image bank of a labelled dataset: built, cached on disk keyed by the settings, reused.

:func:`segmenter_cfg` is the one place the segmenter's settings are put together from a run's ``views``,
``render``, ``bank`` and ``bish``; :func:`segmenter_for` gives the segmenter of a dataset, loading its cached bank
when one matches (settings and cloud checksums) and building and caching it otherwise.
"""

import dataclasses
import hashlib
import json
import sys
from pathlib import Path

import torch

from bishtorch.data.dataset import DataCfg, ObjectDataset
from bishtorch.paths import cache_dir
from bishtorch.pipeline.bank import BankCfg, BankMismatchError, ImageBank
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.structures import SurfelCloud

__all__ = ["segmenter_cfg", "bank_cache_path", "build_bank", "bank_without", "segmenter_for"]


def segmenter_cfg(settings) -> SegmenterCfg:
    """The :class:`SegmenterCfg` of any settings object with ``views``, ``render``, ``bank`` and ``bish``."""
    return SegmenterCfg(settings.views, settings.render, settings.bank, settings.bish)


def bank_cache_path(data: DataCfg, seg: SegmenterCfg, folder: str | Path | None = None) -> Path:
    """Where the bank of ``data`` with ``seg``'s settings is cached: ``<folder>/bank-<data.name>-<key>.pt``, the key
    a hash of the data settings (cache folder excluded) and the views / render / bank settings."""
    d = dataclasses.asdict(data)
    d.pop("cache_dir", None)
    bank = dataclasses.asdict(seg.bank)
    bank.pop("batch_clouds", None)                              # does not change the bank
    blob = json.dumps({"data": d, "views": dataclasses.asdict(seg.views), "render": dataclasses.asdict(seg.render),
                       "bank": bank}, sort_keys=True, default=str)
    key = hashlib.sha256(blob.encode()).hexdigest()[:16]
    root = Path(folder) if folder else Path(data.cache_dir or cache_dir()) / "banks"
    return root / f"bank-{data.name}-{key}.pt"


def build_bank(clouds: list[SurfelCloud], seg: SegmenterCfg, progress: bool = False
               ) -> tuple[ImageBank, list[torch.Tensor]]:
    """:meth:`ImageBank.build` that also returns the object-to-object distances it chose the prototypes from
    (so that :func:`bank_without` can choose a sub-bank's prototypes without computing them again)."""
    bank = ImageBank.build(clouds, seg.views, seg.render, seg.bank, progress, prototypes=False)
    dist = bank.object_distances(seg.bank.mode, progress)
    bank.prototypes = bank.choose_prototypes(seg.bank.k_proto, seg.bank.proto_seed, seg.bank.mode, progress,
                                             object_dist=dist)
    return bank, dist


def bank_without(bank: ImageBank, dist: list[torch.Tensor], exclude: list[str], cfg: BankCfg) -> ImageBank:
    """The bank as if built without the objects named ``exclude`` (:meth:`ImageBank.subset`), its prototypes
    chosen from the rows and columns of ``dist`` (:func:`build_bank`) that remain: the same bank, prototypes
    included, as :meth:`ImageBank.build` of the remaining clouds."""
    drop = {bank.object_names.index(n) for n in exclude}
    keep = [o for o in range(len(bank.object_names)) if o not in drop]
    sub = bank.subset(keep)
    cat = bank.object_category.cpu()
    sub_dist = []
    for name in sub.categories:
        c = bank.categories.index(name)
        objs = torch.nonzero(cat == c).flatten().tolist()
        m = torch.tensor([o not in drop for o in objs])
        sub_dist.append(dist[c][m][:, m])
    sub.prototypes = sub.choose_prototypes(cfg.k_proto, cfg.proto_seed, cfg.mode, object_dist=sub_dist)
    return sub


def segmenter_for(data: DataCfg, seg: SegmenterCfg, device: torch.device, folder: str | Path | None = None,
                  progress: bool = False) -> tuple[BishSegmenter, dict]:
    """The segmenter of the dataset ``data``: its cached bank when one matches (settings and cloud checksums),
    else a bank built and cached. Returns ``(segmenter, info)``, ``info``: path, loaded (bool), objects."""
    dataset = ObjectDataset.from_cfg(data, progress=progress)
    clouds = dataset.clouds(progress=progress)
    path = bank_cache_path(data, seg, folder)
    loaded = False
    bank = None
    if path.is_file():
        try:
            bank = ImageBank.load(path, seg.views, seg.render, seg.bank, clouds)
            loaded = True
        except BankMismatchError as e:
            print(f"bishtorch: rebuilding the image bank ({e})", file=sys.stderr)
    if bank is None:
        bank, _ = build_bank([c.to(device) for c in clouds], seg, progress)
        bank.save(path)
    bank = bank.to(device)
    return BishSegmenter(bank, seg), {"path": str(path), "loaded": loaded, "objects": len(bank.object_names),
                                      "categories": list(bank.categories)}

"""The image bank: the preprocessed labelled dataset (label images and slabs of every view of every cloud).

Built once from labelled clouds (render -> label images -> slabs of both directions with ``K_d`` slabs ->
prototypes per category), saved to and loaded from one file with the settings and the data checksums it was
built from. Loading with other settings is an error, never a silent rebuild.
"""

import dataclasses
import hashlib
import io
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import torch
from torch import Tensor
from tqdm.auto import tqdm

from bishtorch.checks import check_at_least, check_choice, trusted
from bishtorch.device import synchronize
from bishtorch.errors import ChecksumError, FileFormatError, InputError
from bishtorch.ops.image_distance import image_distance, prepare_slabs
from bishtorch.ops.slabs import MODES, cut_slabs_hv
from bishtorch.pipeline.match import select_slabs
from bishtorch.pipeline.prototypes import kmedoids, object_distance_matrix
from bishtorch.pipeline.render import RenderCfg, label_images, render_views
from bishtorch.pipeline.views import ViewsCfg
from bishtorch.provenance import read_sealed, write_sealed
from bishtorch.structures import CloudBatch, Slabs, SurfelCloud, check_clouds, concat_slabs

BANK_FORMAT = 2             # 2: sealed (schema version and payload checksum); 1: a bare torch file, still read
_PAYLOAD_KEYS = ("categories", "label_names", "object_names", "object_category", "image_object", "image_view",
                 "labels", "slabs_h", "slabs_v", "prototypes", "settings", "checksums")


@dataclass
class BankCfg:
    """How the bank is built.

    Attributes:
        k_data: slabs per dataset image (paper: 5).
        k_proto: prototype objects per category (paper: 2).
        proto_seed: seed of the k-medoids start.
        mode: ``"fidelity"`` (the released code) or ``"clean"`` for slab cutting and the DP.
        batch_clouds: clouds rendered per batch while building.
    """

    k_data: int = 5
    k_proto: int = 2
    proto_seed: int = 0
    mode: str = "fidelity"
    batch_clouds: int = 4

    def __post_init__(self):
        check_at_least(self, 1, "k_data", "k_proto", "batch_clouds")
        check_choice("mode", self.mode, MODES)


def cloud_checksum(cloud: SurfelCloud) -> str:
    """sha256 of a cloud's points, normals, radii and labels."""
    h = hashlib.sha256()
    for t in (cloud.points, cloud.normals, cloud.radii, cloud.labels):
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


class BankChunk(NamedTuple):
    """A batch of rendered bank clouds (:func:`render_bank_views`)."""

    clouds: list[SurfelCloud]
    index: Tensor            # [b, V, H, W] index images (-1 background)
    labels: Tensor           # [b * V, H, W] int8 label images (-1 background or unlabelled)
    slabs_h: Slabs           # [b * V, K_d] slabs of the label images' foreground, both directions
    slabs_v: Slabs
    render_s: float          # seconds of rendering the batch


def render_bank_views(clouds: list[SurfelCloud], views: ViewsCfg, render: RenderCfg, cfg: BankCfg,
                      batch_clouds: int, progress: bool = False) -> Iterator[BankChunk]:
    """Render labelled clouds from the virtual views a few at a time, label and cut their images (``K_d``)."""
    bar = tqdm(total=len(clouds), desc="render + slabs", unit="cloud", disable=not progress)
    for lo in range(0, len(clouds), batch_clouds):
        part = clouds[lo:lo + batch_clouds]
        batch = CloudBatch.from_clouds(part)
        t0 = time.perf_counter()
        index = render_views(batch, views, render).index                                # [b, V, H, W]
        synchronize(index.device)
        render_s = time.perf_counter() - t0
        with trusted():                               # the index images just rendered from the batch
            lab = label_images(index, batch.labels).flatten(0, 1).to(torch.int8)
        h, v = cut_slabs_hv(lab >= 0, cfg.k_data, cfg.mode)
        yield BankChunk(part, index, lab, h, v, render_s)
        bar.update(len(part))
    bar.close()


class BankMismatchError(FileFormatError):
    """A saved bank was built with other settings or data than those requested, or cannot be read faithfully
    (torn, altered, inconsistent); the message names the file and the first difference."""


class BankChecksumError(BankMismatchError, ChecksumError):
    """A saved bank's payload does not match its checksum or schema version."""


@dataclass
class ImageBank:
    """Label images and slabs of every view of every labelled cloud, grouped by category.

    Images are ordered by (category, object name, view index); ties in retrieval go to the first.

    Attributes:
        categories: sorted category names ``[C]``.
        label_names: label names per category.
        object_names: ``[O]`` object names; ``object_category [O]`` their category index.
        image_object: ``[M]`` object index of each image; ``image_view [M]`` its view index.
        labels: ``[M, H, W]`` int8 label images (-1 background).
        slabs_h, slabs_v: ``[M, K_d]`` slabs of both directions.
        prototypes: ``[C]`` lists of prototype object indices.
        settings: the views, render and bank settings it was built with (plain dicts).
        checksums: ``[O]`` sha256 of each source cloud.
    """

    categories: list[str]
    label_names: dict[str, tuple[str, ...]]
    object_names: list[str]
    object_category: Tensor
    image_object: Tensor
    image_view: Tensor
    labels: Tensor
    slabs_h: Slabs
    slabs_v: Slabs
    prototypes: list[list[int]]
    settings: dict
    checksums: list[str]

    # --- derived views of the bank ---------------------------------------------------------------------------
    @property
    def image_category(self) -> Tensor:
        """``[M]`` category index of each image."""
        return self.object_category[self.image_object]

    def category_images(self, c: int) -> Tensor:
        """Indices of the images of category ``c``."""
        return torch.nonzero(self.image_category == c).flatten()

    def prototype_images(self) -> Tensor:
        """Indices of the images of all prototype objects, in category order."""
        protos = torch.tensor([o for ps in self.prototypes for o in ps], dtype=torch.long)
        return torch.nonzero(torch.isin(self.image_object, protos)).flatten()

    def to(self, device) -> "ImageBank":
        mv = lambda s: Slabs(*(t.to(device) for t in s))  # noqa: E731
        return dataclasses.replace(self, object_category=self.object_category.to(device),
                                   image_object=self.image_object.to(device), image_view=self.image_view.to(device),
                                   labels=self.labels.to(device), slabs_h=mv(self.slabs_h), slabs_v=mv(self.slabs_v))

    # --- building --------------------------------------------------------------------------------------------
    @classmethod
    def build(cls, clouds: list[SurfelCloud], views: ViewsCfg, render: RenderCfg, cfg: BankCfg = BankCfg(),
              progress: bool = False, prototypes: bool = True) -> "ImageBank":
        """Render, cut and index labelled clouds; choose prototypes per category.

        Args:
            clouds: labelled clouds (labels in their category's label ids); all on one device.
            views, render, cfg: settings (stored in the bank).
            progress: show progress bars.
            prototypes: choose the prototypes (else left empty, for :meth:`subset` and
                :meth:`choose_prototypes` later).
        """
        clouds = check_clouds("ImageBank.build: clouds", clouds)
        for i, c in enumerate(clouds):
            if not c.label_names:
                raise InputError(f"ImageBank.build: clouds[{i}] ({c.name}): expected a table of label names, got none")
            if not bool((c.labels >= 0).any()):
                raise InputError(f"ImageBank.build: clouds[{i}] ({c.name}): expected labelled points, all are -1")
        order = sorted(range(len(clouds)), key=lambda i: (clouds[i].category, clouds[i].name))
        clouds = [clouds[i] for i in order]
        lab_chunks, sh, sv = [], [], []
        for chunk in render_bank_views(clouds, views, render, cfg, cfg.batch_clouds, progress):
            lab_chunks.append(chunk.labels)
            sh.append(chunk.slabs_h)
            sv.append(chunk.slabs_v)
        bank = cls.from_parts(clouds, torch.cat(lab_chunks, 0), concat_slabs(sh), concat_slabs(sv), views, render, cfg)
        if prototypes:
            bank.prototypes = bank.choose_prototypes(cfg.k_proto, cfg.proto_seed, cfg.mode, progress)
        return bank

    @classmethod
    def from_parts(cls, clouds: list[SurfelCloud], labels: Tensor, slabs_h: Slabs, slabs_v: Slabs,
                   views: ViewsCfg, render: RenderCfg, cfg: BankCfg) -> "ImageBank":
        """Index already rendered and cut views (prototypes not chosen).

        Args:
            clouds: ``O`` labelled clouds sorted by (category, name).
            labels: ``[O * V, H, W]`` int8 label images, object-major.
            slabs_h, slabs_v: their ``K_d`` slabs ``[O * V, K_d]``.
        """
        names = [c.name for c in clouds]
        if names != [c.name for c in sorted(clouds, key=lambda c: (c.category, c.name))]:
            raise ValueError("ImageBank.from_parts: clouds must be sorted by (category, name)")
        if len(set(names)) != len(names):
            raise ValueError("ImageBank: object names must be unique")
        categories = sorted({c.category for c in clouds})
        label_names = {}
        for c in clouds:
            if label_names.setdefault(c.category, c.label_names) != c.label_names:
                raise ValueError(f"ImageBank: {c.name} has labels {c.label_names}, other {c.category} "
                                 f"objects have {label_names[c.category]}")
        if labels.shape[0] % len(clouds):
            raise ValueError(f"ImageBank.from_parts: {labels.shape[0]} images for {len(clouds)} clouds")
        V = labels.shape[0] // len(clouds)
        dev = labels.device
        return cls(
            categories=categories, label_names=label_names, object_names=names,
            object_category=torch.tensor([categories.index(c.category) for c in clouds], device=dev),
            image_object=torch.arange(len(clouds), device=dev).repeat_interleave(V),
            image_view=torch.arange(V, device=dev).repeat(len(clouds)),
            labels=labels, slabs_h=slabs_h, slabs_v=slabs_v, prototypes=[],
            settings=_settings(views, render, cfg), checksums=[cloud_checksum(c) for c in clouds],
        )

    def object_distances(self, mode: str, progress: bool = False) -> list[Tensor]:
        """Object-to-object BiSH_s distances within each category (bish_spec.md 7.2).

        Returns:
            per category ``c``, an ``[O_c, O_c]`` float64 matrix over its objects in bank order.
        """
        out = []
        for c in tqdm(range(len(self.categories)), desc="object distances", disable=not progress):
            idx = self.category_images(c)
            objs = torch.unique(self.image_object[idx])
            h, v = prepare_slabs(select_slabs(self.slabs_h, idx)), prepare_slabs(select_slabs(self.slabs_v, idx))
            D = image_distance(h, v, h, v, mode).D                      # [m, m], both cut with K_d
            out.append(object_distance_matrix(D, torch.searchsorted(objs, self.image_object[idx]), len(objs)))
        return out

    def choose_prototypes(self, k: int, seed: int, mode: str, progress: bool = False,
                          object_dist: list[Tensor] | None = None) -> list[list[int]]:
        """k-medoids on the object-to-object BiSH_s distance within each category (bish_spec.md 7.2).

        Args:
            object_dist: the output of :meth:`object_distances`, when already computed.
        """
        dist = self.object_distances(mode, progress) if object_dist is None else object_dist
        out = []
        for c, M in enumerate(dist):
            objs = torch.nonzero(self.object_category.cpu() == c).flatten()
            out.append(objs.tolist() if len(objs) <= k else [int(objs[i]) for i in kmedoids(M, k, seed)])
        return out

    def subset(self, objects) -> "ImageBank":
        """The bank of some of its objects (as if built from those clouds alone, prototypes not chosen).

        Args:
            objects: object indices (any order; the result keeps bank order).
        """
        keep = torch.unique(torch.as_tensor(objects, dtype=torch.long).cpu())
        if len(keep) == 0 or int(keep[0]) < 0 or int(keep[-1]) >= len(self.object_names):
            raise IndexError(f"ImageBank.subset: object indices must be in [0, {len(self.object_names)})")
        dev = self.labels.device
        cats_kept = torch.unique(self.object_category.cpu()[keep])
        categories = [self.categories[int(c)] for c in cats_kept]
        new_cat = torch.full((len(self.categories),), -1, dtype=torch.long)
        new_cat[cats_kept] = torch.arange(len(cats_kept))
        new_obj = torch.full((len(self.object_names),), -1, dtype=torch.long)
        new_obj[keep] = torch.arange(len(keep))
        images = torch.nonzero(torch.isin(self.image_object, keep.to(dev))).flatten()
        return ImageBank(
            categories=categories, label_names={c: self.label_names[c] for c in categories},
            object_names=[self.object_names[int(o)] for o in keep],
            object_category=new_cat[self.object_category.cpu()[keep]].to(dev),
            image_object=new_obj.to(dev)[self.image_object[images]], image_view=self.image_view[images],
            labels=self.labels[images], slabs_h=select_slabs(self.slabs_h, images),
            slabs_v=select_slabs(self.slabs_v, images), prototypes=[], settings=dict(self.settings),
            checksums=[self.checksums[int(o)] for o in keep],
        )

    # --- persistence -----------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the bank to one file atomically, sealed (:func:`~bishtorch.provenance.write_sealed`)."""
        payload = {
            "format": BANK_FORMAT, "categories": self.categories, "label_names": self.label_names,
            "object_names": self.object_names, "object_category": self.object_category.cpu(),
            "image_object": self.image_object.cpu(), "image_view": self.image_view.cpu(),
            "labels": self.labels.cpu(), "slabs_h": tuple(t.cpu() for t in self.slabs_h),
            "slabs_v": tuple(t.cpu() for t in self.slabs_v), "prototypes": self.prototypes,
            "settings": json.dumps(self.settings, sort_keys=True), "checksums": self.checksums,
        }
        buf = io.BytesIO()
        torch.save(payload, buf)
        return write_sealed(path, buf.getvalue(), "image bank", BANK_FORMAT)

    @classmethod
    def load(cls, path: str | Path, views: ViewsCfg | None = None, render: RenderCfg | None = None,
             cfg: BankCfg | None = None, clouds: list[SurfelCloud] | None = None) -> "ImageBank":
        """Load a saved bank, checking it against the requested settings and source clouds.

        Raises:
            BankChecksumError: the payload does not match its checksum or schema version (torn, altered, old).
            BankMismatchError: a setting or a cloud checksum differs (the message names the first difference), or
                the payload is not a consistent bank (a missing key, bad JSON settings, label images and slabs of
                different counts, ...).
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no image bank file")
        sealed = read_sealed(path, "image bank", BANK_FORMAT, BankChecksumError)
        try:
            p = torch.load(io.BytesIO(sealed) if sealed is not None else path, map_location="cpu", weights_only=True)
        except Exception as e:  # noqa: BLE001 - any unpickling failure means a corrupt or foreign file
            raise BankMismatchError(f"{path}: not a readable image bank ({' '.join(str(e).split())[:200]})") from None
        fmt = p.get("format") if isinstance(p, dict) else p
        if fmt != (BANK_FORMAT if sealed is not None else 1):
            raise BankMismatchError(f"{path}: unknown bank format {fmt!r}: rebuild it")
        bank = _bank_of_payload(cls, p, path)
        if views is not None and render is not None and cfg is not None:
            want = _settings(views, render, cfg)
            for key in sorted(set(want) | set(bank.settings)):
                if want.get(key) != bank.settings.get(key):
                    raise BankMismatchError(f"{path}: bank built with {key}={bank.settings.get(key)}, "
                                            f"requested {key}={want.get(key)}")
        if clouds is not None:
            got = {c.name: cloud_checksum(c) for c in clouds}
            known = dict(zip(bank.object_names, bank.checksums, strict=True))
            if set(got) != set(known):
                raise BankMismatchError(f"{path}: bank holds objects {sorted(known)[:5]}..., requested "
                                        f"{sorted(got)[:5]}... ({len(known)} vs {len(got)})")
            for name in sorted(got):
                if got[name] != known[name]:
                    raise BankMismatchError(f"{path}: cloud {name} differs from the one the bank was built from")
        return bank


def _bank_of_payload(cls, p: dict, path: Path) -> ImageBank:
    """The bank of a loaded payload, its keys, types and counts checked (:class:`BankMismatchError` naming the
    file and what is wrong)."""
    missing = [k for k in _PAYLOAD_KEYS if k not in p]
    if missing:
        raise BankMismatchError(f"{path}: the bank's payload lacks {missing}: rebuild it")
    try:
        settings = json.loads(p["settings"])
        bank = cls(
            categories=list(p["categories"]), label_names={k: tuple(v) for k, v in p["label_names"].items()},
            object_names=list(p["object_names"]), object_category=p["object_category"],
            image_object=p["image_object"], image_view=p["image_view"], labels=p["labels"],
            slabs_h=Slabs(*p["slabs_h"]), slabs_v=Slabs(*p["slabs_v"]), prototypes=p["prototypes"],
            settings=settings, checksums=list(p["checksums"]),
        )
    except (TypeError, ValueError, AttributeError) as e:
        raise BankMismatchError(f"{path}: not a consistent image bank ({e}): rebuild it") from None
    M, O = len(bank.image_object), len(bank.object_names)
    counts = {"labels": len(bank.labels), "image_view": len(bank.image_view), "slabs_h": len(bank.slabs_h.n),
              "slabs_v": len(bank.slabs_v.n)}
    bad = {k: n for k, n in counts.items() if n != M}
    if bad or len(bank.object_category) != O or len(bank.checksums) != O or not isinstance(settings, dict):
        raise BankMismatchError(f"{path}: inconsistent image bank ({M} images, {O} objects; found {bad or counts}, "
                                f"{len(bank.object_category)} object categories, {len(bank.checksums)} checksums): "
                                "rebuild it")
    return bank


def _flatten(prefix: str, d: dict) -> dict:
    return {f"{prefix}.{k}": (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _settings(views: ViewsCfg, render: RenderCfg, cfg: BankCfg) -> dict:
    out = {}
    out.update(_flatten("views", dataclasses.asdict(views)))
    out.update(_flatten("render", dataclasses.asdict(render)))
    bank = dataclasses.asdict(cfg)
    bank.pop("batch_clouds")                                   # does not change the result
    out.update(_flatten("bank", bank))
    return out

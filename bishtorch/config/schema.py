"""Top-level settings of each command (what a primary config of ``configs/`` is converted into)."""

from dataclasses import dataclass, field

from bishtorch.data.dataset import DataCfg
from bishtorch.pipeline.bank import BankCfg
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import BishCfg
from bishtorch.pipeline.views import ViewsCfg


@dataclass
class DemoCfg:
    """``bishtorch demo``: hold one object out of a small labelled dataset, segment it with BiSH-PA, write pictures.

    Attributes:
        data: the objects (default: procedural, no download).
        views: virtual viewpoints.
        render: image size, focal length, clipping, splatting.
        bank: dataset image settings (slabs, prototypes).
        bish: matching and fusion settings.
        holdout: name of the held-out object (``None``: the first object of the first category).
        out_dir: output folder (created; files are replaced atomically).
        device: ``"cpu"``, ``"cuda"`` or ``"auto"``.
    """

    data: DataCfg = field(default_factory=DataCfg)
    views: ViewsCfg = field(default_factory=ViewsCfg)
    render: RenderCfg = field(default_factory=RenderCfg)
    bank: BankCfg = field(default_factory=BankCfg)
    bish: BishCfg = field(default_factory=BishCfg)
    holdout: str | None = None
    out_dir: str = "outputs/demo"
    device: str = "cpu"

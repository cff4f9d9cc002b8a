"""Top-level settings of each command (what a primary config of ``configs/`` is converted into)."""

from dataclasses import dataclass, field

from bishtorch.data.dataset import DataCfg
from bishtorch.eval.protocol import ProtocolCfg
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


@dataclass
class ParamsCfg:
    """Name of a parameter set (the values themselves are set in views/render/bank/bish by its config)."""

    id: str = "pi1"
    name: str = "Pi1"


@dataclass
class EvalCfg:
    """``bishtorch evaluate``: cross-validated BiSH-PA categorization and segmentation (paper Tables II, III).

    Attributes:
        experiment_name: experiment the run belongs to (``paper_table2``, ``paper_table3``, ...).
        table: paper table the run reproduces (``"II"`` or ``"III"``).
        name: run name (its folder under ``out_root/experiment_name``).
        data, views, render, bank, bish: as for :class:`DemoCfg`.
        params: parameter-set name (Table II's Pi1..Pi5).
        protocol: folds, repetitions, seeds.
        out_root: root of the run folders.
        device: ``"cpu"``, ``"cuda"`` or ``"auto"``.
        threads: torch (and numba) CPU threads; ``None`` = library default.
        progress: progress bars.
    """

    experiment_name: str = "evaluate"
    table: str = "II"
    name: str = "run"
    data: DataCfg = field(default_factory=DataCfg)
    views: ViewsCfg = field(default_factory=ViewsCfg)
    render: RenderCfg = field(default_factory=RenderCfg)
    bank: BankCfg = field(default_factory=BankCfg)
    bish: BishCfg = field(default_factory=BishCfg)
    params: ParamsCfg = field(default_factory=ParamsCfg)
    protocol: ProtocolCfg = field(default_factory=ProtocolCfg)
    out_root: str = "outputs"
    device: str = "cpu"
    threads: int | None = None
    progress: bool = True

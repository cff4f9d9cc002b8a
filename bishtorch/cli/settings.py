"""Run settings of each command: what a primary config of ``configs/`` is converted into (frozen dataclasses).

They live with the CLI: each is made of the library's own settings (``DataCfg``, ``SegmenterCfg``'s parts,
``SceneStagesCfg``, ``TaskCfg``, ...), which the commands hand to one library function each.
"""

import dataclasses
from dataclasses import dataclass, field

from bishtorch.config.convert import ConfigError
from bishtorch.data.dataset import DataCfg
from bishtorch.device import check_device_name
from bishtorch.eval.protocol import ProtocolCfg
from bishtorch.grasp import CandidateCfg
from bishtorch.perception.occupancy import OccupancyCfg
from bishtorch.pipeline.bank import BankCfg
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import BishCfg
from bishtorch.pipeline.views import ViewsCfg
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan_path import ScanPathCfg
from bishtorch.sensor.camera import CameraCfg
from bishtorch.task import ScenePipelineCfg, SceneStagesCfg, TaskCfg, segmenter_cfg


class _SegmenterSettings:
    """Mixin of the run settings with ``views``, ``render``, ``bank``, ``bish`` and ``device``."""

    def __post_init__(self):
        check_device_name(self.device)

    def segmenter_cfg(self):
        """The segmenter's settings: :func:`bishtorch.task.bank.segmenter_cfg` of ``self``."""
        return segmenter_cfg(self)


@dataclass(frozen=True)
class DemoCfg(_SegmenterSettings):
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


@dataclass(frozen=True)
class ParamsCfg:
    """Name of a parameter set (the values themselves are set in views/render/bank/bish by its config)."""

    id: str = "pi1"
    name: str = "Pi1"


@dataclass(frozen=True)
class EvalCfg(_SegmenterSettings):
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


@dataclass(frozen=True)
class SegmentSceneCfg(_SegmenterSettings):
    """``bishtorch segment-scene`` (``configs/scene.yaml``).

    Attributes:
        recording: the ``.mcap`` file (the command's positional argument).
        category: report the clusters of this category (``None``: all clusters).
        out: output folder (``None``: ``outputs/segment-scene/<recording stem>``).
        data, views, render, bank, bish: the labelled dataset and the BiSH-PA settings, as for ``bishtorch demo``.
        pipeline: fusion, clusters, viewpoint filter.
        device: ``"cpu"``, ``"cuda"`` or ``"auto"``.
        bank_cache: folder of cached image banks (``None``: ``<data.cache_dir or $BISHTORCH_CACHE or .cache>/banks``).
        pose_tolerance_ns: a ``/tf`` transform (or ``/joint_states`` message) serves a frame within this time.
        progress: progress bars while a bank is built.
    """

    recording: str = ""
    category: str | None = None
    out: str | None = None
    data: DataCfg = field(default_factory=DataCfg)
    views: ViewsCfg = field(default_factory=ViewsCfg)
    render: RenderCfg = field(default_factory=RenderCfg)
    bank: BankCfg = field(default_factory=BankCfg)
    bish: BishCfg = field(default_factory=BishCfg)
    pipeline: SceneStagesCfg = field(default_factory=SceneStagesCfg)
    device: str = "cpu"
    bank_cache: str | None = None
    pose_tolerance_ns: int = 0
    progress: bool = True


@dataclass(frozen=True)
class DemoSceneCfg:
    """The demo's scene part (``scene:`` in ``configs/demo.yaml``): a two-object tabletop scan, segmented.

    Attributes:
        enabled: run it.
        objects: categories of the procedural objects placed on the table (object ``i`` has shape seed
            ``object_seed + i``: not an object of the bank, whose seeds are derived from ``data.seed``).
        object_seed: first shape seed.
        placement_seed: placement on the table (:func:`~bishtorch.scene.tabletop.make_scene`).
        noise_seed: depth-noise seed.
        camera: the depth camera (``configs/camera/astra_s.yaml``), before ``camera_scale``.
        camera_scale: image size and intrinsics scaled by this (``0.5``: 320 x 240, the same field of view).
        scan: the scan path (``configs/scan/default.yaml``, fewer poses per arc in the demo).
        noise: depth noise; ``None`` = noise-free frames.
        pipeline: fusion, clusters, viewpoint filter (must equal ``segment-scene``'s to reproduce the result).
        joint_speed, dwell_s: capture-time model of :func:`~bishtorch.scene.scan.capture_times`.
    """

    enabled: bool = True
    objects: list[str] = field(default_factory=lambda: ["cup", "hammer"])
    object_seed: int = 1000
    placement_seed: int = 0
    noise_seed: int = 0
    camera: CameraCfg = field(default_factory=CameraCfg)
    camera_scale: float = 0.5
    scan: ScanPathCfg = field(default_factory=ScanPathCfg)
    noise: NoiseCfg | None = field(default_factory=NoiseCfg)
    pipeline: SceneStagesCfg = field(default_factory=SceneStagesCfg)
    joint_speed: float = 0.5
    dwell_s: float = 0.5

    def pipeline_cfg(self) -> ScenePipelineCfg:
        """The scene pipeline's settings: ``pipeline`` with the scaled camera, the noise and the capture times."""
        p = self.pipeline
        return ScenePipelineCfg(fusion=p.fusion, clusters=p.clusters, view_filter=p.view_filter,
                                camera=self.scaled_camera(), noise=self.noise, joint_speed=self.joint_speed,
                                dwell_s=self.dwell_s)

    def scaled_camera(self) -> CameraCfg:
        """``camera`` with its image size and intrinsics scaled by ``camera_scale``."""
        s, c = self.camera_scale, self.camera
        if not s > 0:
            raise ConfigError(f"scene.camera_scale must be positive, got {s}")
        w, h = round(c.width * s), round(c.height * s)
        if w < 8 or h < 8:
            raise ConfigError(f"scene.camera_scale={s} leaves a {w} x {h} px camera (need >= 8 x 8)")
        return dataclasses.replace(c, width=w, height=h, fx=c.fx * w / c.width, fy=c.fy * h / c.height,
                                   cx=c.cx * w / c.width, cy=c.cy * h / c.height)



def _occupancy_default() -> OccupancyCfg:
    return OccupancyCfg(hi=(1.35, 0.5, 0.4), ray_stride=4)      # as configs/trials.yaml


def _task_default() -> TaskCfg:
    return TaskCfg(max_grasps=40, candidates=CandidateCfg(num_samples=60))


@dataclass(frozen=True)
class GraspCfg(SegmentSceneCfg):
    """``bishtorch grasp`` (``configs/grasp.yaml``): :class:`SegmentSceneCfg` (``category``
    is required here) plus

    Attributes:
        part: the part to grasp (label name or index as text).
        occupancy: the occupancy grid of the recording's frames.
        task: grasp and motion planning.
    """

    part: str | None = None
    occupancy: OccupancyCfg = field(default_factory=_occupancy_default)
    task: TaskCfg = field(default_factory=_task_default)


@dataclass(frozen=True)
class DemoGraspCfg:
    """The demo's grasp (``scene.grasp`` in ``configs/demo.yaml``): the task on the demo scene.

    Attributes:
        enabled: run it.
        category, part: the request.
        occupancy, task: as for :class:`GraspCfg`.
    """

    enabled: bool = True
    category: str = "cup"
    part: str = "handle"
    occupancy: OccupancyCfg = field(default_factory=_occupancy_default)
    task: TaskCfg = field(default_factory=_task_default)

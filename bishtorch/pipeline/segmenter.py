"""BiSH-PA segmenter: the only module that knows the order of the stages.

``BishSegmenter.build(clouds, cfg)`` renders and indexes labelled clouds into an :class:`ImageBank`;
``categorize`` scores test clouds against the prototypes of every category, ``segment`` transfers part labels
from the best-matching bank view of each test view and fuses them on the points, ``predict`` does both.

Yaw search (``BishCfg.yaw_search_deg``, beyond the paper): each test cloud is rendered turned about the vertical
axis by every angle of the list; the turn whose best category score is smallest is kept (ties: the first angle)
and segmented. A cloud turned by an angle between the bank's azimuth steps is matched against views that fall
between the bank's; one of the turns brings its views back within half a search step of the bank's.
"""

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.checks import check_at_least, check_choice, check_setting, check_shape, check_tensor
from bishtorch.data.orient import yaw_cloud
from bishtorch.errors import InputError
from bishtorch.ops.image_distance import image_distance, prepare_slabs
from bishtorch.ops.slab_dp import INF_COST
from bishtorch.ops.slabs import MODES, SlabsHV, cut_slabs_hv
from bishtorch.pipeline.bank import BankCfg, ImageBank
from bishtorch.pipeline.match import category_scores, select_slabs
from bishtorch.pipeline.render import RenderCfg, render_views
from bishtorch.pipeline.transfer import fuse, transfer_and_vote, vote_order
from bishtorch.pipeline.views import ViewsCfg, view_angles
from bishtorch.structures import CloudBatch, SurfelCloud, check_clouds

MIN_POINTS = 10


@dataclass
class BishCfg:
    """BiSH-PA matching and fusion settings.

    Attributes:
        k_test: slabs per test image (paper: 10).
        mode: ``"fidelity"`` (the released code, quirks included) or ``"clean"`` (spec's fixes: exact nearest
            foreground fill, uniform weights, no "white" votes, +inf for degenerate DPs, smoothing to
            convergence).
        categorize: ``"released"`` (test-to-prototype sum), ``"symmetric"`` (paper eq. 3) or ``"eq4"`` (paper eq. 4:
            the released sum against every bank image of each category, not only the prototypes').
        fusion: ``"knn"`` (the released code's smoothing) or ``"graphcut"`` (alpha-expansion, Potts).
        graphcut_k, graphcut_lambda: kNN graph size and Potts weight of the graph cut.
        max_bytes: memory bound of the distance computation (chunked over bank images).
        top_k: retrieval: the ``k`` best bank views of each test view transfer and vote (paper: 1), the ``j``-th
            weighted by ``(1 + d_1) / (1 + d_j)`` (its distance ``d_j`` against the best one's ``d_1``).
        yaw_search_deg: yaw search (module docstring): the turns tried, in degrees; ``()`` = off (the paper). With
            the bank's 45-degree azimuth step, ``(0, 15, 30)`` leaves every cloud within 7.5 degrees of a view.
        yaw_search_score: the score that picks the turn: ``"categorize"`` (the categorization's own) or
            ``"prototypes"`` (the released score against the prototypes; with ``categorize="eq4"`` the costly
            score then runs at the kept turn only).
    """

    k_test: int = 10
    mode: str = "fidelity"
    categorize: str = "released"
    fusion: str = "knn"
    graphcut_k: int = 10
    graphcut_lambda: float = 0.5
    max_bytes: int = 2**31
    top_k: int = 1
    yaw_search_deg: tuple[float, ...] = ()
    yaw_search_score: str = "categorize"

    @property
    def yaw_turns(self) -> tuple[float, ...]:
        """The turns every test cloud is rendered at: ``yaw_search_deg``, or ``(0,)`` when the search is off."""
        return self.yaw_search_deg or (0.0,)

    def __post_init__(self):
        check_at_least(self, 1, "k_test", "graphcut_k", "max_bytes", "top_k")
        check_at_least(self, 0, "graphcut_lambda")
        check_choice("mode", self.mode, MODES)
        check_choice("categorize", self.categorize, ("released", "symmetric", "eq4"))
        check_choice("fusion", self.fusion, ("knn", "graphcut"))
        check_choice("yaw_search_score", self.yaw_search_score, ("categorize", "prototypes"))
        self.yaw_search_deg = tuple(float(a) for a in self.yaw_search_deg)
        check_setting("yaw_search_deg", self.yaw_search_deg, all(math.isfinite(a) for a in self.yaw_search_deg)
                      and len(set(self.yaw_search_deg)) == len(self.yaw_search_deg), "distinct finite angles")


@dataclass
class SegmenterCfg:
    views: ViewsCfg = field(default_factory=ViewsCfg)
    render: RenderCfg = field(default_factory=RenderCfg)
    bank: BankCfg = field(default_factory=BankCfg)
    bish: BishCfg = field(default_factory=BishCfg)


class TestViews(NamedTuple):
    """Rendered and cut test views of a batch of clouds (``T = B * V`` images)."""

    index: Tensor          # [B, V, H, W] point ids, -1 background
    valid: Tensor          # [B, V] bool: view used (subset, non-empty silhouette)
    slabs_h: object        # PreparedSlabs [T, K_t]
    slabs_v: object


class Prediction(NamedTuple):
    """Result for one cloud.

    Attributes:
        category: predicted category name.
        scores: ``[C]`` categorization scores (smaller is better).
        labels: ``[N]`` final point labels in the predicted category's label ids (-1 = "white" in fidelity).
        labels_voted: ``[N]`` labels after voting and 1-NN fill, before fusion.
        matches: ``[V]`` bank image matched by each test view (-1 for unused views).
        match_dist: ``[V]`` their distances.
        turn_deg: the yaw search's kept turn of the cloud (degrees; 0 when the search is off).
    """

    category: str
    scores: Tensor
    labels: Tensor
    labels_voted: Tensor
    matches: Tensor
    match_dist: Tensor
    turn_deg: float = 0.0


class BishSegmenter:
    """Categorize and segment point clouds by projective analysis against a labelled image bank."""

    def __init__(self, bank: ImageBank, cfg: SegmenterCfg = SegmenterCfg()):
        self.bank = bank
        self.cfg = cfg
        self._prepared: dict[str, tuple] = {}   # bank slabs with their range-maximum tables, per image subset

    @classmethod
    def build(cls, clouds: list[SurfelCloud], cfg: SegmenterCfg = SegmenterCfg(),
              progress: bool = False) -> "BishSegmenter":
        """The segmenter of the bank of labelled ``clouds`` (:meth:`ImageBank.build`: each cloud validated with its
        labels, a label-name table and at least one labelled point)."""
        return cls(ImageBank.build(clouds, cfg.views, cfg.render, cfg.bank, progress), cfg)

    @classmethod
    def load(cls, path, cfg: SegmenterCfg = SegmenterCfg(), clouds=None) -> "BishSegmenter":
        return cls(ImageBank.load(path, cfg.views, cfg.render, cfg.bank, clouds), cfg)

    def save(self, path):
        return self.bank.save(path)

    # --- stages ----------------------------------------------------------------------------------------------
    def render_test(self, clouds: list[SurfelCloud], views: Tensor | None = None) -> TestViews:
        """Render test clouds into index images and cut them into ``k_test`` slabs.

        With the yaw search on, each cloud is rendered at each of the ``n = len(yaw_search_deg)`` turns: batch
        entry ``b * n + k`` is cloud ``b`` turned by angle ``k`` (its index images index the cloud's own points).

        Args:
            clouds: ``B`` test clouds.
            views: optional ``[V]`` (or ``[B, V]``) bool mask of the virtual views to use (viewpoint-aware filter;
                not with the yaw search, since a turn moves the views the mask was computed for).

        Returns:
            :class:`TestViews` of ``B * n`` images sets.
        """
        clouds = check_clouds("clouds", clouds, labels=False, min_points=MIN_POINTS)
        views = self._check_views(views, len(clouds))
        turns = self.cfg.bish.yaw_turns
        if len(turns) > 1 and views is not None:
            raise InputError("views: the yaw search cannot take a view mask (a turn moves the masked views)")
        batch = CloudBatch.from_clouds([yaw_cloud(c, a) for c in clouds for a in turns], labels=False)
        index = render_views(batch, self.cfg.views, self.cfg.render).index
        B, V, H, W = index.shape
        h, v = cut_slabs_hv((index >= 0).reshape(B * V, H, W), self.cfg.bish.k_test, self.cfg.bish.mode)
        return self.test_views(index, h, v, views)

    def _check_views(self, views, B: int) -> Tensor | None:
        """The view mask at the door: ``[V]`` or ``[B, V]`` of bools (or 0 / 1), ``V`` the settings' views."""
        if views is None:
            return None
        V = len(view_angles(self.cfg.views))
        views = check_tensor("views", views, None, "bool")
        check_shape("views", views, (V,) if views.dim() == 1 else (B, V))
        return views.bool()

    def test_views(self, index: Tensor, slabs_h, slabs_v, views: Tensor | None = None) -> TestViews:
        """Test views from rendered index images and their ``k_test`` slabs.

        Args:
            index: ``[B, V, H, W]`` index images (-1 background).
            slabs_h, slabs_v: their slabs ``[B * V, K_t]`` (:class:`Slabs` or prepared).
            views: optional ``[V]`` or ``[B, V]`` bool mask of the views to use.
        """
        B, V = index.shape[:2]
        valid = index.flatten(2).amax(-1) >= 0                    # (index >= 0).any(): 20x slower on CPU
        if views is not None:
            valid &= views.to(valid.device).bool().expand(B, V)
        return TestViews(index, valid, prepare_slabs(slabs_h), prepare_slabs(slabs_v))

    def _bank_slabs(self, key: str, images: Tensor) -> tuple:
        """Prepared bank slabs of ``images`` (built once per key: a category or the prototypes)."""
        if key not in self._prepared:
            bank = self.bank
            self._prepared[key] = (prepare_slabs(select_slabs(bank.slabs_h, images)),
                                   prepare_slabs(select_slabs(bank.slabs_v, images)))
        return self._prepared[key]

    def _distances(self, test: TestViews, images: Tensor, key: str) -> Tensor:
        """``[B, V, len(images)]`` BiSH distances; unused views get ``INF_COST``."""
        bh, bv = self._bank_slabs(key, images)
        D = image_distance(test.slabs_h, test.slabs_v, bh, bv, self.cfg.bish.mode,
                           max_bytes=self.cfg.bish.max_bytes).D
        B, V = test.valid.shape
        return D.reshape(B, V, -1).masked_fill(~test.valid[..., None], INF_COST)

    def categorize_views(self, test: TestViews, variant: str | None = None) -> Tensor:
        """``[B, C]`` scores against the prototypes, or every bank image with ``categorize="eq4"`` (unused views
        count 0 in the released sum); ``variant`` overrides ``cfg.bish.categorize``."""
        variant = variant or self.cfg.bish.categorize
        if variant == "eq4":
            images, key, variant = torch.arange(len(self.bank.image_object)), "all", "released"
        else:
            images, key = self.bank.prototype_images(), "prototypes"
        D = self._distances(test, images, key).to(torch.float64)
        D = D.masked_fill(D >= INF_COST, float("inf"))
        if variant == "released":
            D = D.masked_fill(~test.valid[..., None], 0.0)               # unused views add nothing
        return category_scores(D, self.bank.image_category[images], len(self.bank.categories), variant)

    def pick_turn(self, scores: Tensor, category: int | None = None) -> tuple[Tensor, Tensor]:
        """The yaw search's choice per cloud (identity when it is off).

        Args:
            scores: ``[B * n, C]`` :meth:`categorize_views` of :meth:`render_test`'s batch (``n`` turns per cloud).
            category: score only this category (a known category, :meth:`segment`); else the best of all.

        Returns:
            ``entry [B]`` batch entry of each cloud's kept turn (first on ties) and its ``[B, C]`` scores.
        """
        n = len(self.cfg.bish.yaw_turns)
        s = scores.reshape(-1, n, scores.shape[-1])                      # [B, n, C]
        best = s.amin(-1) if category is None else s[..., category]      # [B, n]
        k = best.argmin(1)                                               # first turn on ties
        entry = torch.arange(s.shape[0], device=s.device) * n + k
        return entry, scores[entry]

    def categorize_turns(self, test: TestViews) -> tuple[Tensor, Tensor]:
        """Categorize :meth:`render_test`'s batch, the yaw search included.

        Returns:
            ``entry [B]`` the batch entry (kept turn) of each cloud and its ``[B, C]`` category scores.
        """
        cfg = self.cfg.bish
        if len(cfg.yaw_turns) == 1 or cfg.yaw_search_score == "categorize":
            return self.pick_turn(self.categorize_views(test))
        entry = self.pick_turn(self.categorize_views(test, "released"))[0]      # the prototypes' score picks
        return entry, torch.cat([self.categorize_views(_one(test, int(e))) for e in entry])

    def segment_views(self, cloud: SurfelCloud, test: TestViews, b: int, category: int) -> Prediction:
        """Segment cloud ``cloud`` (entry ``b`` of ``test``) with the bank images of ``category``."""
        cfg, bank = self.cfg.bish, self.bank
        images = bank.category_images(category)
        D = self._distances(_one(test, b), images, f"category:{category}")[0]   # [V, m]
        valid = test.valid[b]
        n_valid = int(valid.sum())
        V = valid.shape[0]
        L = len(bank.label_names[bank.categories[category]])
        matches = torch.full((V,), -1, dtype=torch.long, device=D.device)
        dist = torch.full((V,), INF_COST, dtype=torch.long, device=D.device)
        if n_valid == 0:
            raise InputError(f"cloud {cloud.name}: no virtual view shows it (empty silhouettes or no view selected)")
        M = D.shape[1]
        vid = torch.nonzero(valid).flatten()
        key = D[vid].long() * M + torch.arange(M, device=D.device)     # distinct keys: ties go to the first image
        rank = key.topk(min(cfg.top_k, M), -1, largest=False).indices  # [n, k] ascending
        d_sel = D[vid[:, None], rank]                                   # in (object, view) order
        matches[vid] = images[rank[:, 0]]
        dist[vid] = d_sel[:, 0]
        keep = (d_sel < INF_COST) | (torch.arange(rank.shape[1], device=D.device) == 0)   # [n, k]
        pair_view, pair_rank = torch.nonzero(keep, as_tuple=True)       # (test view, rank) pairs that vote
        rep, pair_img, pair_d = vid[pair_view], images[rank[pair_view, pair_rank]], d_sel[pair_view, pair_rank]
        T = b * V + rep
        th = SlabsHV(select_slabs(test.slabs_h.slabs, T), select_slabs(test.slabs_v.slabs, T))
        mh = SlabsHV(select_slabs(bank.slabs_h, pair_img), select_slabs(bank.slabs_v, pair_img))
        pts = cloud.points.to(D.device)
        index = test.index[b] if len(rep) == V else test.index[b].index_select(0, rep)   # a view, not a copy
        weight = None if cfg.top_k == 1 else ((1.0 + d_sel[pair_view, 0]) / (1.0 + pair_d)).float()
        res = transfer_and_vote(pts, index, th, mh, bank.labels.index_select(0, pair_img), L, cfg.mode,
                                order=vote_order(pair_d), view_weight=weight)
        final = fuse(pts, res, L, cfg.fusion, cfg.mode, cfg.graphcut_k, cfg.graphcut_lambda)
        lab = res.labels_voted
        turns = self.cfg.bish.yaw_turns
        return Prediction(bank.categories[category], torch.empty(0), final, lab, matches, dist, turns[b % len(turns)])

    # --- public API ------------------------------------------------------------------------------------------
    def categorize(self, clouds: list[SurfelCloud] | SurfelCloud, views: Tensor | None = None) -> list[str]:
        """Predicted category of each cloud (ties: the first category in sorted order)."""
        clouds = check_clouds("clouds", clouds, labels=False)
        scores = self.categorize_turns(self.render_test(clouds, views))[1]
        return [self.bank.categories[int(i)] for i in scores.argmin(1)]

    def segment(self, cloud: SurfelCloud, category: str, views: Tensor | None = None) -> Prediction:
        """Part labels of ``cloud`` assuming it belongs to ``category``."""
        if category not in self.bank.categories:
            raise InputError(f"category: {category!r} not in the bank ({', '.join(self.bank.categories)})")
        c = self.bank.categories.index(category)
        test = self.render_test([cloud], views)
        entry = self.pick_turn(self.categorize_views(test), c)[0] if len(self.cfg.bish.yaw_turns) > 1 else [0]
        return self.segment_views(cloud, test, int(entry[0]), c)

    def predict(self, clouds: list[SurfelCloud] | SurfelCloud, views: Tensor | None = None) -> list[Prediction]:
        """Categorize, then segment with the predicted category, for one cloud or a batch."""
        clouds = check_clouds("clouds", clouds, labels=False)
        test = self.render_test(clouds, views)
        entry, scores = self.categorize_turns(test)
        out = []
        for b, cloud in enumerate(clouds):
            c = int(scores[b].argmin())
            p = self.segment_views(cloud, test, int(entry[b]), c)
            out.append(p._replace(scores=scores[b]))
        return out


def _one(test: TestViews, b: int) -> TestViews:
    """Cloud ``b`` of a batch of test views (slabs stay the prepared ones of that cloud's images)."""
    from bishtorch.ops.image_distance import _select

    B, V = test.valid.shape
    return TestViews(test.index[b:b + 1], test.valid[b:b + 1], _select(test.slabs_h, b * V, (b + 1) * V),
                     _select(test.slabs_v, b * V, (b + 1) * V))

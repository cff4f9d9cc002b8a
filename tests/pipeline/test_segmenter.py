"""BiSH-PA segmenter end to end on tiny procedural data (CPU, small images)."""

import dataclasses

import pytest
import torch

from bishtorch.data.procedural import make_object
from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels
from bishtorch.errors import InputError
from bishtorch.pipeline.bank import BankCfg, BankMismatchError, ImageBank
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import BishCfg, BishSegmenter, SegmenterCfg
from bishtorch.pipeline.views import ViewsCfg

SURFELS = SurfelCfg(method="sample", num_points=600, half_diagonal_m=None, radius_rule="knn")


def tiny_cfg(**bish) -> SegmenterCfg:
    return SegmenterCfg(ViewsCfg(), RenderCfg(image_size=96), BankCfg(), BishCfg(**bish))


@pytest.fixture(scope="module")
def clouds():
    return [mesh_to_surfels(make_object(cat, seed, f"{cat}_{seed}"), SURFELS)
            for cat in ("cup", "hammer") for seed in range(3)]


@pytest.fixture(scope="module")
def segmenter(clouds):
    bank_clouds = [c for c in clouds if not c.name.endswith("_0")]
    return BishSegmenter.build(bank_clouds, tiny_cfg())


def test_predict_smoke(segmenter, clouds):
    test = [c for c in clouds if c.name.endswith("_0")]
    preds = segmenter.predict(test)
    assert [p.category for p in preds] == ["cup", "hammer"]
    for p, c in zip(preds, test, strict=True):
        assert p.labels.shape == (len(c),) and p.scores.shape == (2,)
        L = len(segmenter.bank.label_names[p.category])
        assert int(p.labels.min()) >= -1 and int(p.labels.max()) < L
        assert (p.labels == c.labels).float().mean() > 0.7
        assert ((p.matches >= 0) == (p.match_dist < 2**40)).all()


def test_batch_equals_loop(segmenter, clouds):
    test = [c for c in clouds if c.name.endswith("_0")]
    batch = segmenter.predict(test)
    for p, c in zip(batch, test, strict=True):
        (q,) = segmenter.predict(c)
        assert q.category == p.category
        torch.testing.assert_close(q.scores, p.scores)
        assert torch.equal(q.labels, p.labels) and torch.equal(q.matches, p.matches)


def test_self_segmentation_clean(clouds):
    """Spec invariant 19: the test cloud as its own dataset, same K, clean mode: visible points ~all right."""
    cloud = clouds[0]
    cfg = dataclasses.replace(tiny_cfg(mode="clean", k_test=5), bank=BankCfg(mode="clean"))
    seg = BishSegmenter.build([cloud], cfg)
    test = seg.render_test([cloud])
    pred = seg.segment_views(cloud, test, 0, 0)
    assert (pred.match_dist == 0).all()                       # every view matches itself exactly
    seen = torch.zeros(len(cloud), dtype=torch.bool)
    seen[test.index[test.index >= 0]] = True
    acc = (pred.labels_voted[seen] == cloud.labels[seen]).float().mean()
    assert acc > 0.97


@pytest.mark.parametrize("variant, mode", [("released", "fidelity"), ("symmetric", "clean")])
def test_categorization_variants(segmenter, clouds, variant, mode):
    seg = BishSegmenter(segmenter.bank, tiny_cfg(categorize=variant, mode=mode))
    assert seg.categorize([clouds[0], clouds[3]]) == ["cup", "hammer"]


def test_graphcut_fusion(segmenter, clouds):
    seg = BishSegmenter(segmenter.bank, tiny_cfg(fusion="graphcut"))
    p = seg.segment(clouds[0], "cup")
    assert (p.labels == clouds[0].labels).float().mean() > 0.7


def test_view_subset(segmenter, clouds):
    mask = torch.zeros(40, dtype=torch.bool)
    mask[16:24] = True                                        # the equator only
    p = segmenter.segment(clouds[0], "cup", views=mask)
    assert (p.matches[~mask] == -1).all() and (p.matches[mask] >= 0).all()
    with pytest.raises(ValueError, match="no virtual view"):
        segmenter.segment(clouds[0], "cup", views=torch.zeros(40, dtype=torch.bool))


def test_bad_input(segmenter, clouds):
    c = clouds[0]
    with pytest.raises(InputError, match="'jug' not in the bank"):
        segmenter.segment(c, "jug")
    few = dataclasses.replace(c, points=c.points[:5], normals=c.normals[:5], radii=c.radii[:5], labels=c.labels[:5])
    with pytest.raises(InputError, match="at least 10 points, got 5"):
        segmenter.predict(few)
    bad = dataclasses.replace(c, points=c.points.clone())
    bad.points[3, 1] = float("nan")
    with pytest.raises(InputError, match="points: 1 of 1800 values are NaN or infinite"):
        segmenter.predict(bad)


def test_bank_save_load(segmenter, clouds, tmp_path):
    path = segmenter.save(tmp_path / "bank.pt")
    cfg = tiny_cfg()
    bank_clouds = [c for c in clouds if not c.name.endswith("_0")]
    loaded = ImageBank.load(path, cfg.views, cfg.render, cfg.bank, bank_clouds)
    assert loaded.object_names == segmenter.bank.object_names and loaded.prototypes == segmenter.bank.prototypes
    assert torch.equal(loaded.labels, segmenter.bank.labels)
    for a, b in zip(loaded.slabs_h, segmenter.bank.slabs_h, strict=True):
        assert torch.equal(a, b)
    with pytest.raises(BankMismatchError, match="render.image_size=96, requested render.image_size=128"):
        ImageBank.load(path, cfg.views, RenderCfg(image_size=128), cfg.bank)
    with pytest.raises(BankMismatchError, match="differs"):
        ImageBank.load(path, clouds=[dataclasses.replace(bank_clouds[0], points=bank_clouds[0].points + 1e-3)]
                       + bank_clouds[1:])
    (tmp_path / "junk.pt").write_bytes(b"not a bank")
    with pytest.raises(BankMismatchError, match="not a readable image bank"):
        ImageBank.load(tmp_path / "junk.pt")


def test_yaw_search_settings_are_checked():
    assert BishCfg(yaw_search_deg=[0, 15]).yaw_search_deg == (0.0, 15.0)
    assert BishCfg().yaw_turns == (0.0,)
    for bad in ((0.0, 0.0), (float("inf"),)):
        with pytest.raises(ValueError, match="distinct finite"):
            BishCfg(yaw_search_deg=bad)


def test_yaw_search_keeps_the_turn_that_undoes_a_yaw(segmenter, clouds):
    """A bank object turned by 20 degrees: its views fall between the bank's; of the turns (0, 10, -20) the search
    keeps -20, which renders the bank object again (views closer to the bank's than without the search), and
    predicts what the plain segmenter predicts for that turned cloud."""
    from bishtorch.data.orient import yaw_cloud

    cfg = dataclasses.replace(segmenter.cfg, bish=BishCfg(yaw_search_deg=(0.0, 10.0, -20.0)))
    search = BishSegmenter(segmenter.bank, cfg)
    cloud = next(c for c in clouds if c.name == "hammer_1")                 # in the bank
    turned = yaw_cloud(cloud, 20.0)
    (p,) = search.predict(turned)
    assert p.turn_deg == -20.0 and p.category == "hammer"
    (q,) = segmenter.predict(yaw_cloud(turned, -20.0))
    assert torch.equal(p.labels, q.labels) and torch.equal(p.matches, q.matches)
    torch.testing.assert_close(p.scores, q.scores)
    (r,) = segmenter.predict(turned)                                        # without the search: the views miss
    assert int(r.match_dist.sum()) > 2 * int(p.match_dist.sum()) and r.turn_deg == 0.0
    assert search.segment(turned, "hammer").turn_deg == -20.0
    with pytest.raises(ValueError, match="view mask"):
        search.predict(turned, views=torch.ones(40, dtype=torch.bool))


def test_top_k_on_a_doubled_bank_doubles_the_votes(clouds):
    """Top-k retrieval: with every bank object present twice (same shape, same labels), all 80 images voting,
    each weighted by its distance against the best, give every vote twice, so the labels are those of all 40
    images of the single bank voting (clean mode: unit pixel weights, so the doubled sums are exact)."""
    a, b = clouds[1], clouds[2]                                             # cups
    copy = dataclasses.replace(a, name=a.name + "_copy")
    clean = lambda **k: dataclasses.replace(tiny_cfg(mode="clean", **k), bank=BankCfg(mode="clean"))  # noqa: E731
    one = BishSegmenter.build([a], clean(top_k=40))
    two = BishSegmenter.build([a, copy], clean(top_k=80))
    p, q = one.segment(b, "cup"), two.segment(b, "cup")
    assert torch.equal(p.labels, q.labels) and torch.equal(p.labels_voted, q.labels_voted)
    assert torch.equal(p.match_dist, q.match_dist)
    top1 = BishSegmenter(one.bank, clean()).segment(b, "cup")
    assert torch.equal(top1.matches, p.matches) and not torch.equal(top1.labels_voted, p.labels_voted)
    assert BishSegmenter(two.bank, clean(top_k=200)).segment(b, "cup").labels.shape == p.labels.shape
    with pytest.raises(ValueError, match="top_k"):
        BishCfg(top_k=0)


def test_eq4_scores_against_every_bank_image(segmenter, clouds):
    """categorize="eq4": the released sum over every bank image, whatever the prototypes (here one per category)."""
    bank = segmenter.bank
    assert all(len(p) == 2 for p in bank.prototypes)                        # every object already a prototype
    one = dataclasses.replace(bank, prototypes=[p[:1] for p in bank.prototypes])
    test = segmenter.render_test([clouds[0], clouds[3]])
    every = segmenter.categorize_views(test)
    assert torch.equal(BishSegmenter(one, tiny_cfg(categorize="eq4")).categorize_views(test), every)
    assert not torch.equal(BishSegmenter(one, tiny_cfg()).categorize_views(test), every)
    with pytest.raises(ValueError, match="categorize"):
        BishCfg(categorize="eq5")


def test_yaw_search_scored_by_the_prototypes(segmenter, clouds):
    """yaw_search_score="prototypes": the released score against the prototypes picks the turn, eq. 4 then scores
    the kept turn only."""
    from bishtorch.data.orient import yaw_cloud

    bank = dataclasses.replace(segmenter.bank, prototypes=[p[:1] for p in segmenter.bank.prototypes])
    turns = dict(yaw_search_deg=(0.0, 10.0, -20.0))
    cheap = BishSegmenter(bank, tiny_cfg(categorize="eq4", yaw_search_score="prototypes", **turns))
    turned = yaw_cloud(clouds[1], 20.0)
    test = cheap.render_test([turned])
    entry, scores = cheap.categorize_turns(test)
    released = BishSegmenter(bank, tiny_cfg(**turns)).categorize_views(test)          # [3, C], one per turn
    assert int(entry[0]) == int(released.amin(1).argmin())
    eq4 = BishSegmenter(bank, tiny_cfg(categorize="eq4", **turns)).categorize_views(test)
    torch.testing.assert_close(scores[0], eq4[int(entry[0])])
    assert not torch.equal(released[int(entry[0])], eq4[int(entry[0])])
    (p,) = cheap.predict(turned)
    assert p.turn_deg == turns["yaw_search_deg"][int(entry[0])]
    with pytest.raises(ValueError, match="yaw_search_score"):
        BishCfg(yaw_search_score="best")

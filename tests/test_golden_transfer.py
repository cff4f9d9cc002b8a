"""Golden checks of transfer, pipeline and excluded against the released C++ (skipped without the golden folder)."""

import pytest

from bishtorch.testing.golden import excluded, pipeline, transfer


def _dir(root, name):
    d = root / name
    if not d.is_dir():
        pytest.skip(f"golden set {name} not found")
    return d


def test_transfer_set(golden_root):
    """From the stored slabs and pairs: result_lab exact, P within 1e-3, w within 1e-5."""
    r = transfer.check_set(_dir(golden_root, "transfer"), "fidelity", recut=False)
    assert r.n_cases > 0 and r.n_agree == r.n_cases, r.worst


def test_pipeline_votes_from_stored_maps(golden_root):
    """Votes, arg-max, 1-NN fill and one smoothing sweep from the stored transferred / w."""
    r = pipeline.check_set(_dir(golden_root, "pipeline"), "fidelity", source="stored")
    assert r.n_cases > 0 and r.n_agree == r.n_cases, r.worst


def test_transfer_set_recut(golden_root):
    r = transfer.check_set(_dir(golden_root, "transfer"), "fidelity", recut=True)
    assert r.n_cases > 0 and r.n_agree == r.n_cases, r.worst


def test_pipeline_full_chain(golden_root):
    r = pipeline.check_set(_dir(golden_root, "pipeline"), "fidelity", source="chain")
    assert r.n_cases > 0 and r.n_agree == r.n_cases, r.worst


def test_excluded_handled(golden_root):
    for mode in ("fidelity", "clean"):
        r = excluded.check_set(_dir(golden_root, "excluded"), mode)
        assert not r.counts_for_exit
        assert r.n_cases > 0 and r.n_agree == r.n_cases, r.worst

"""The matching kernels against the released C++ golden vectors (``rows``, ``slabs``, ``distances``)."""

import pytest

from bishtorch.testing.golden import cli, distances, rows, slabs


@pytest.mark.parametrize("module", [rows, slabs, distances], ids=["rows", "slabs", "distances"])
def test_golden_set_agrees(golden_root, module):
    name = module.__name__.rsplit(".", 1)[1]
    set_dir = golden_root / name
    if not set_dir.is_dir():
        pytest.skip(f"no golden set {set_dir}")
    res = module.check_set(set_dir, "fidelity")
    assert res.n_cases > 0
    assert res.n_agree == res.n_cases, res.worst


def test_cli_reports_missing_checker(golden_root, tmp_path, capsys, monkeypatch):
    """A known set whose checker module does not exist counts as a failure (exit 1), the others still run."""
    if not (golden_root / "rows").is_dir():
        pytest.skip("no golden rows")
    (tmp_path / "rows").symlink_to(golden_root / "rows")
    (tmp_path / "future").mkdir()
    monkeypatch.setattr(cli, "KNOWN_SETS", (*cli.KNOWN_SETS, "future"))  # a set without bishtorch...golden.future
    code = cli.main([str(tmp_path), "--sets", "rows,future"])
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("rows: ") and "cases agree" in out[0]
    assert "future: not implemented" in out and code == 1
    assert out[-1].startswith("golden: ") and out[-1].endswith("cases agree")


def test_cli_refuses_sets_without_cases(tmp_path, capsys):
    """Set folders that hold no case check nothing: an error (exit 2), not '0/0 cases agree' and exit 0."""
    (tmp_path / "rows").mkdir()
    (tmp_path / "slabs").mkdir()
    assert cli.main([str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert "no golden case found" in captured.err and "golden: 0/0" not in captured.out


def test_transfer_set_slabs_agree(golden_root):
    """The ``transfer`` set also stores the released code's slabs of its inputs: re-cut and compare.
    (It holds a persistence tie, ``sqrt(18)*22`` vs ``sqrt(8)*33``, that float32-rounded weights
    get wrong.)"""
    import numpy as np

    from bishtorch.ops.slabs import cut_slabs
    from bishtorch.testing.golden.slabs import slab_mismatch, slabs_from_npz

    path = golden_root / "transfer" / "transfer.npz"
    if not path.is_file():
        pytest.skip(f"no {path}")
    z = np.load(path)
    for prefix, sil, K in (("test", z["test_sil"], 10), ("data", z["data_lab"] >= 0, 5)):
        for d, img in (("h", sil), ("v", sil.transpose(0, 2, 1))):
            bad = slab_mismatch(cut_slabs(img, K), slabs_from_npz(z, prefix, d))
            assert not bad.any(), f"{prefix} {d}: {z[prefix + '_names'][bad]}"

"""The SLURM path, exercised locally: a two-job ``bishtorch evaluate`` sweep through Hydra's submitit launcher with
its local executor (``hydra/launcher=submitit_local``: the same launcher code as ``hydra/launcher=slurm``, jobs in
subprocesses instead of SLURM jobs). Needs the ``cluster`` extra, which ``scripts/setup.sh`` installs."""

import json

import pytest

from bishtorch.cli import evaluate
from tests.eval.test_evaluate_cli import TINY

pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="the cluster extra is not installed")


def test_two_job_sweep_through_submitit_local(tmp_path):
    out = tmp_path / "runs"
    args = ["-m", *TINY, "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=20", f"out_root={out}",
            "experiment_name=slurm_local", "bish.fusion=knn,graphcut"]
    assert evaluate.main(args) == 0
    runs = sorted(p for p in (out / "slurm_local").iterdir() if (p / "run.json").is_file())
    assert [p.name for p in runs] == ["procedural-pi1-fidelity-graphcut-released-as_distributed",
                                      "procedural-pi1-fidelity-knn-released-as_distributed"]
    for p in runs:
        run = json.loads((p / "run.json").read_text())
        assert run["status"] == "complete" and run["config"]["bish"]["fusion"] in p.name
        assert sorted(f.name for f in (p / "folds").iterdir()) == ["r00_f0.json", "r00_f1.json"]
        assert json.loads((p / "summary.json").read_text())["n_clouds"] == 8
    assert list((out / "slurm_local").rglob("*_result.pkl")), "the jobs ran through submitit"

"""Every config in configs/ composes with Hydra and converts into its typed settings."""

import pytest

from baselines.pointnet.config import TrainRunCfg
from bishtorch.cli.demo import build_settings as build_demo_settings
from bishtorch.cli.hydra_compose import CONFIG_DIR, compose
from bishtorch.cli.rd_build import RDBuildCfg
from bishtorch.cli.settings import DemoCfg, EvalCfg, GraspCfg, SegmentSceneCfg
from bishtorch.cli.trials import make_cfg as make_trials_cfg
from bishtorch.config.convert import ConfigError, build
from bishtorch.eval.trials import TrialsCfg
from bishtorch.grasp.hand import HandCfg
from bishtorch.scene.scan_path import ScanPathCfg
from bishtorch.sensor.camera import CameraCfg

SCHEMAS = {"demo": DemoCfg, "train": TrainRunCfg, "evaluate": EvalCfg, "rd_build": RDBuildCfg,
           "scene": SegmentSceneCfg, "trials": TrialsCfg, "grasp": GraspCfg}


def _demo(d: dict) -> DemoCfg:
    return build_demo_settings(d)[0]                              # as bishtorch demo does (scene parts checked)


# How each entry point turns its composed config into settings (as its CLI does).
BUILDERS = {name: (lambda d, cls=cls: build(cls, d)) for name, cls in SCHEMAS.items()}
BUILDERS.update({"demo": _demo, "scene": lambda d: build(SegmentSceneCfg, {**d, "recording": "scan.mcap"}),
                 "grasp": lambda d: build(GraspCfg, {**d, "recording": "scan.mcap"}),
                 "trials": make_trials_cfg})
# Groups not (yet) used by a primary config compose on their own into their settings dataclass.
GROUP_SCHEMAS = {"camera": CameraCfg, "scan": ScanPathCfg, "hand": HandCfg}
# Groups in the global package set keys elsewhere: what each option must have set.
GLOBAL_GROUPS = {
    "mode": lambda cfg, option: cfg.render.mode == cfg.bank.mode == cfg.bish.mode == option,
    "params": lambda cfg, option: cfg.params.id == option,
    "experiment": lambda cfg, option: cfg.experiment_name == option,
}


def primaries() -> list[str]:
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def group_options() -> list[tuple[str, str]]:
    return sorted((d.name, p.stem) for d in CONFIG_DIR.iterdir() if d.is_dir() for p in d.glob("*.yaml"))


def default_groups(primary: str) -> set[str]:
    """Config groups named in a primary config's defaults list."""
    import yaml

    entries = yaml.safe_load((CONFIG_DIR / f"{primary}.yaml").read_text()).get("defaults", [])
    return {k for e in entries if isinstance(e, dict) for k in e}


def test_every_primary_has_a_schema():
    assert set(primaries()) <= set(SCHEMAS), f"add a schema for {set(primaries()) - set(SCHEMAS)}"


@pytest.mark.parametrize("name", primaries())
def test_primary_composes(name):
    cfg = BUILDERS[name](compose(name))
    assert isinstance(cfg, SCHEMAS[name])


@pytest.mark.parametrize("group, option", group_options())
def test_group_option_composes(group, option):
    users = [p for p in primaries() if group in default_groups(p)]
    if not users:
        assert group in GROUP_SCHEMAS, f"configs/{group}/{option}.yaml is used by no primary config and has no schema"
        node = compose(f"{group}/{option}")[group]  # a group file composed alone sits under its group key
        assert isinstance(build(GROUP_SCHEMAS[group], node), GROUP_SCHEMAS[group])
        return
    for primary in users:
        cfg = BUILDERS[primary](compose(primary, [f"{group}={option}"]))
        if group in GLOBAL_GROUPS:
            assert GLOBAL_GROUPS[group](cfg, option)
        else:
            assert getattr(cfg, group) is not None


def test_typo_names_the_key():
    with pytest.raises(ConfigError, match=r"data\.surfels: unknown key\(s\) \['nmu_points'\]"):
        _demo(compose("demo", ["+data.surfels.nmu_points=3"]))
    with pytest.raises(ConfigError, match=r"data\.source: 'ply' is not one of"):
        _demo(compose("demo", ["data.source=ply"]))


def test_paper_tables_sweep_the_paper_settings():
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from bishtorch.pipeline.views import view_rotations

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        t2 = hydra_compose("evaluate", ["experiment=paper_table2"], return_hydra_config=True)
        t3 = hydra_compose("evaluate", ["experiment=paper_table3"], return_hydra_config=True)
    assert t2.hydra.mode.name == "MULTIRUN" and t2.hydra.sweeper.params.params == "pi1,pi2,pi3,pi4,pi5"
    assert "joblib" in t2.hydra.launcher._target_.lower()
    assert t3.protocol.folds == 4 and t3.params.id == "pi1"
    seeds = [int(x) for x in t3.hydra.sweeper.params["protocol.seed"].split(",")]
    covered = sorted(s + r for s in seeds for r in range(t3.protocol.repetitions))
    assert covered == list(range(10))                          # 10 repetitions, fold seeds 0..9
    for name, (size, kd, kt, views) in {"pi1": (256, 5, 10, 40), "pi2": (512, 5, 10, 40), "pi3": (256, 10, 20, 40),
                                         "pi4": (256, 5, 10, 24), "pi5": (256, 5, 10, 60)}.items():
        cfg = build(EvalCfg, compose("evaluate", [f"params={name}"]))
        n_views = len(view_rotations(cfg.views))
        assert (cfg.render.image_size, cfg.bank.k_data, cfg.bish.k_test, n_views) == (size, kd, kt, views)


def test_build_frozen_settings_with_literal_fields():
    """Run settings are frozen; a ``Literal`` field rejects other values with the key path."""
    import dataclasses

    from bishtorch.cli.settings import GraspCfg, SegmentSceneCfg
    from bishtorch.config.convert import ConfigError
    from bishtorch.perception.viewpoint_filter import ViewFilterCfg

    cfg = build(SegmentSceneCfg, {"pipeline": {"view_filter": {"on_empty": "none"}}})
    assert cfg.pipeline.view_filter == ViewFilterCfg(on_empty="none")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.category = "cup"
    with pytest.raises(ConfigError, match=r"pipeline\.view_filter\.on_empty"):
        build(GraspCfg, {"pipeline": {"view_filter": {"on_empty": "maybe"}}})
    with pytest.raises(ConfigError, match=r"data\.source"):
        build(SegmentSceneCfg, {"data": {"source": "nowhere"}})

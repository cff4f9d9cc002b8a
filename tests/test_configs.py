"""Every config in configs/ composes with Hydra and converts into its typed settings."""

import pytest

from baselines.pointnet.config import TrainRunCfg
from bishtorch.cli.hydra_compose import CONFIG_DIR, compose
from bishtorch.config.convert import ConfigError, build
from bishtorch.config.schema import DemoCfg
from bishtorch.scene.camera import CameraCfg
from bishtorch.scene.scan_path import ScanPathCfg

SCHEMAS = {"demo": DemoCfg, "train": TrainRunCfg}
# Groups not (yet) used by a primary config compose on their own into their settings dataclass.
GROUP_SCHEMAS = {"camera": CameraCfg, "scan": ScanPathCfg}


def primaries() -> list[str]:
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def group_options() -> list[tuple[str, str]]:
    return sorted((d.name, p.stem) for d in CONFIG_DIR.iterdir() if d.is_dir() for p in d.glob("*.yaml"))


def test_every_primary_has_a_schema():
    assert set(primaries()) <= set(SCHEMAS), f"add a schema for {set(primaries()) - set(SCHEMAS)}"


@pytest.mark.parametrize("name", primaries())
def test_primary_composes(name):
    cfg = build(SCHEMAS[name], compose(name))
    assert isinstance(cfg, SCHEMAS[name])


@pytest.mark.parametrize("group, option", group_options())
def test_group_option_composes(group, option):
    users = [p for p in primaries() if group in compose(p)]
    if not users:
        assert group in GROUP_SCHEMAS, f"configs/{group}/{option}.yaml is used by no primary config and has no schema"
        node = compose(f"{group}/{option}")[group]  # a group file composed alone sits under its group key
        assert isinstance(build(GROUP_SCHEMAS[group], node), GROUP_SCHEMAS[group])
        return
    for primary in users:
        cfg = build(SCHEMAS[primary], compose(primary, [f"{group}={option}"]))
        assert getattr(cfg, group) is not None


def test_typo_names_the_key():
    with pytest.raises(ConfigError, match=r"data\.surfels: unknown key\(s\) \['nmu_points'\]"):
        build(DemoCfg, compose("demo", ["+data.surfels.nmu_points=3"]))
    with pytest.raises(ConfigError, match=r"data\.source: 'ply' is not one of"):
        build(DemoCfg, compose("demo", ["data.source=ply"]))

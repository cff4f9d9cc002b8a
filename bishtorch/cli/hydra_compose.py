"""Hydra at the edge: compose a primary config of ``configs/`` with overrides into a plain dict."""

from pathlib import Path

from bishtorch.paths import REPO_ROOT

CONFIG_DIR = REPO_ROOT / "configs"


def compose(config_name: str, overrides: list[str] | None = None, config_dir: Path = CONFIG_DIR) -> dict:
    """Compose ``configs/<config_name>.yaml`` with Hydra overrides (``key=value``, ``group=option``).

    Returns:
        the resolved configuration as a plain ``dict`` (no OmegaConf objects leak out).
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        cfg = hydra_compose(config_name=config_name, overrides=list(overrides or []))
    out = OmegaConf.to_container(cfg, resolve=True)
    out.pop("hydra", None)
    return out

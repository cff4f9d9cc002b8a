"""Default locations of the shared, read-only material (paper data, golden vectors) and the cache.

Every default can be overridden: ``BISHTORCH_SHARED`` (folder holding ``data/`` and ``golden/``),
``BISHTORCH_PSB`` (the labelled PSB folder or ``.tar.xz``), ``BISHTORCH_CACHE`` (cache folder).
"""

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def shared_dir() -> Path:
    """The shared folder: ``$BISHTORCH_SHARED``, else ``<repo>/../shared``."""
    env = os.environ.get("BISHTORCH_SHARED")
    return Path(env) if env else REPO_ROOT.parent / "shared"


def golden_dir() -> Path:
    return shared_dir() / "golden"


def psb_dir() -> Path:
    """The labelled PSB: ``$BISHTORCH_PSB``, else ``<shared>/data/psb_labeled``."""
    env = os.environ.get("BISHTORCH_PSB")
    return Path(env) if env else shared_dir() / "data" / "psb_labeled"


def cache_dir() -> Path:
    """Cache for derived data (surfel clouds, image banks): ``$BISHTORCH_CACHE``, else ``<repo>/.cache``."""
    env = os.environ.get("BISHTORCH_CACHE")
    return Path(env) if env else REPO_ROOT / ".cache"

"""The public API: the curated ``__all__`` of the packages a user imports from, pinned in ``tests/api_surface.json``.

Adding or removing a public name is a decision: change the JSON file in the same commit (and the README's API
examples when they use it)."""

import importlib
import json
from pathlib import Path

import pytest

SURFACE = json.loads((Path(__file__).parent / "api_surface.json").read_text())


@pytest.mark.parametrize("module", sorted(SURFACE))
def test_public_names_are_pinned(module):
    mod = importlib.import_module(module)
    assert sorted(mod.__all__) == SURFACE[module], f"{module}.__all__ changed: update tests/api_surface.json"


@pytest.mark.parametrize("module", sorted(SURFACE))
def test_public_names_resolve(module):
    mod = importlib.import_module(module)
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing, f"{module}.__all__ names what it does not define: {missing}"


def test_readme_examples_import_what_they_use():
    """The README's Python examples import only pinned public names."""
    import re

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert blocks, "the README has Python examples"
    for block in blocks:
        for mod, names in re.findall(r"^from (bishtorch[\w.]*) import ([^\n(]+)$", block, flags=re.M):
            public = SURFACE.get(mod)
            assert public is not None, f"README imports from {mod}, which has no pinned public API"
            unknown = [n.strip() for n in names.split(",") if n.strip() not in public]
            assert not unknown, f"README imports non-public names from {mod}: {unknown}"

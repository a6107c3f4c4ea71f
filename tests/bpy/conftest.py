"""Fixtures for tests that need Blender (bpy); tests/conftest.py has already isolated it."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).absolute().parents[2] / "tools"))
from addon_loader import load_addon  # noqa: E402


@pytest.fixture(scope="session")
def addon(repo_root):
    """The add-on's module, enabled from this checkout for the whole session."""
    mod = load_addon(repo_root)
    yield mod
    import addon_utils  # only importable once bpy is

    addon_utils.disable(mod.__name__, default_set=True)

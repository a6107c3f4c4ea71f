"""Fixtures for tests that need Blender (bpy); tests/conftest.py has already isolated it."""

import importlib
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


@pytest.fixture
def bpy(addon):
    """bpy with an empty scene (read_homefile keeps the add-on enabled; factory settings would not)."""
    import bpy as _bpy

    if _bpy.context.object is not None and _bpy.context.object.mode != 'OBJECT':
        _bpy.ops.object.mode_set(mode='OBJECT')
    _bpy.ops.wm.read_homefile(use_empty=True)
    return _bpy


@pytest.fixture(scope="module")
def bm(addon):
    """The add-on's mesh I/O module (operators/blender_mesh.py)."""
    return importlib.import_module(addon.__name__ + ".operators.blender_mesh")


@pytest.fixture(scope="module")
def core(addon):
    """The add-on's copy of the DEC core, the one the operators call."""
    return importlib.import_module(addon.__name__ + ".dec")


@pytest.fixture(scope="module")
def read_polymesh(bm, core):
    """ob -> the dec PolyMesh of ob's mesh, built from its arrays (PolyMesh.from_csr, not through the
    operators' topology cache)."""
    return lambda ob: core.PolyMesh.from_csr(bm.read_positions(ob.data), *bm.read_faces(ob.data),
                                             drop_unused=True)

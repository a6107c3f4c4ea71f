"""Suite-wide setup that must happen before anything imports bpy.

bpy reads BLENDER_USER_RESOURCES once, at import time; without it even a factory reset
writes into the real ~/.config/blender, so the suite points it at a throw-away directory.
"""

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).absolute().parent.parent


def _real_blender_config() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(base) / "blender"


def _snapshot(root: Path) -> dict:
    """Map every path under ``root`` to its mtime (empty when ``root`` is absent)."""
    if not root.exists():
        return {}
    snap = {str(root): root.stat().st_mtime_ns}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath, name)
            snap[str(p)] = p.lstat().st_mtime_ns
    return snap


if "bpy" in sys.modules:
    raise RuntimeError("bpy was imported before tests/conftest.py; user-resource isolation would be lost")

_REAL_CONFIG = _real_blender_config()
_REAL_CONFIG_BEFORE = _snapshot(_REAL_CONFIG)

if "BLENDER_USER_RESOURCES" not in os.environ:
    _tmp = tempfile.mkdtemp(prefix="dec_blender_user_")
    os.environ["BLENDER_USER_RESOURCES"] = _tmp
    # Registered before bpy is imported, so it runs after bpy's own exit handlers.
    atexit.register(shutil.rmtree, _tmp, ignore_errors=True)

# `import dec` must work without Blender, exactly as tools/demo.py and users see it.
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def real_blender_config():
    """(path of the real Blender config dir, its snapshot taken before bpy could be imported)."""
    return _REAL_CONFIG, _REAL_CONFIG_BEFORE


@pytest.fixture(scope="session")
def snapshot_dir():
    return _snapshot

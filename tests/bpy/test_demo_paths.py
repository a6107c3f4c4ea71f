"""tools/demo.py refuses to overwrite its input (issue 7, security hygiene): with the output
folder pointed at a temp dir that holds the input under the demo's output name, the demo stops
before writing and the input is byte-for-byte unchanged."""
import hashlib
import importlib.util
import shutil
from pathlib import Path

import pytest

import robustness_log

ROOT = Path(__file__).absolute().parents[2]


def test_demo_refuses_to_overwrite_its_input(addon, tmp_path, monkeypatch, capsys):
    spec = importlib.util.spec_from_file_location("dec_demo_paths_under_test", ROOT / "tools" / "demo.py")
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    monkeypatch.setattr(demo, "OUT", str(tmp_path))
    victim = tmp_path / "demo_smooth.obj"                    # the name the demo writes its OBJ to
    shutil.copy(ROOT / "tests" / "data" / "spot_control_mesh.obj", victim)
    digest = hashlib.sha256(victim.read_bytes()).hexdigest()

    with pytest.raises(SystemExit, match="refusing to overwrite the input"):
        demo.smoothing_demo(str(victim))

    assert hashlib.sha256(victim.read_bytes()).hexdigest() == digest
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo_smooth.obj"]   # no .blend either
    robustness_log.record("security", check="tools/demo.py refuses to overwrite its input file "
                          "(input named like its output: SystemExit, input unchanged, nothing written)",
                          result="passed")

"""The CLI turns every HandoverError into one readable line and a non-zero exit."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from PIL import Image

from llm_handover.cli.main import main


def test_help_lists_verbs(capsys):
    parser_rc = main([])
    err = capsys.readouterr().err
    assert parser_rc == 2
    for verb in ("demo", "run", "eval"):
        assert verb in err


def test_run_missing_scene_is_one_line(tmp_path, capsys):
    rc = main(["run", "--scene", str(tmp_path / "nope"), "--task", "hand me the hammer"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("error: ") and "is not a directory" in err[0]


def test_run_without_input(capsys):
    rc = main(["run", "--task", "hand me the hammer"])
    assert rc == 2
    assert "pass --scene DIR" in capsys.readouterr().err


def test_run_corrupt_depth_subprocess(tmp_path):
    d = tmp_path / "scene"
    d.mkdir()
    Image.fromarray(np.zeros((48, 64, 3), np.uint8)).save(d / "color.png")
    (d / "depth.png").write_bytes(b"not a png")
    (d / "intrinsics.json").write_text('{"fx": 50, "fy": 50, "cx": 32, "cy": 24, "width": 64, "height": 48}')
    p = subprocess.run([sys.executable, "-m", "llm_handover.cli.main", "run", "--scene", str(d), "--task", "x"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ") and "depth.png" in lines[-1] and "not a readable image" in lines[-1]
    assert "Traceback" not in p.stderr


def test_run_flags_reach_the_pipeline_config():
    """``--complete-back`` switches on the mirrored back (off by default), ``--no-constraints`` the paper's rule."""
    from llm_handover.cli.main import build_parser
    from llm_handover.cli.run import config_from_args

    p = build_parser()
    default = config_from_args(p.parse_args(["run", "--scene", "x", "--task", "hand me the mug"]))
    assert not default.complete_back and default.constraints
    on = config_from_args(p.parse_args(["run", "--scene", "x", "--task", "hand me the mug", "--complete-back",
                                        "--no-constraints"]))
    assert on.complete_back and not on.constraints

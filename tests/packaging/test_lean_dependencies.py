"""The package runs without the dependencies it dropped (embreex, manifold3d, fpsample, imageio) and without trimesh's undeclared ray-casting fallback (rtree): each is blocked by a
``sys.meta_path`` finder in a fresh interpreter, which then runs the demo pipeline (with the simulated
handover: mesh splitting, convex pieces, ray queries, the GIF) and the analytic ray-cast scenes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BLOCKED = ("embreex", "manifold3d", "fpsample", "imageio", "rtree")

_BLOCKER = textwrap.dedent("""
    import sys
    BLOCKED = set(sys.argv[1].split(","))
    class Hide:  # wraps each import finder: a blocked module is not found, as if it were not installed
        def __init__(self, finder):
            self.finder = finder
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                return None
            find = getattr(self.finder, "find_spec", None)
            return find(name, path, target) if find else None
        def __getattr__(self, attr):
            return getattr(self.finder, attr)
    sys.meta_path[:] = [Hide(f) for f in sys.meta_path]
    for m in list(sys.modules):
        if m.split(".")[0] in BLOCKED:
            del sys.modules[m]
""")


def _run(code: str, blocked: tuple[str, ...], tmp_path: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"), LLM_HANDOVER_ALLOW_MODEL_REQUESTS="0")
    script = tmp_path / "blocked.py"
    script.write_text(_BLOCKER + textwrap.dedent(code))
    return subprocess.run([sys.executable, str(script), ",".join(blocked), str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=timeout, cwd=tmp_path)


def test_blocker_really_blocks(tmp_path):
    r = _run("import importlib.util\nassert importlib.util.find_spec('manifold3d') is None\nimport manifold3d\n",
             BLOCKED, tmp_path)
    assert r.returncode != 0 and "No module named 'manifold3d'" in r.stderr


@pytest.mark.slow
def test_demo_pipeline_and_simulation_without_the_dropped_dependencies(tmp_path):
    r = _run("""
        import json, sys
        from pathlib import Path
        from llm_handover.cli.main import main
        out = Path(sys.argv[2]) / "demo"
        rc = main(["demo", "--object", "mug", "--out", str(out), "--simulate", "--json"])
        assert rc == 0, rc
        assert not (set(BLOCKED) & {m.split(".")[0] for m in sys.modules}), "a blocked module got imported"
    """, BLOCKED, tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout)
    assert doc["reasoning"]["human_grasp_part"] == "handle"
    assert "success" in doc["simulation"]
    run = tmp_path / "demo" / "run"
    assert (run / "handover.gif").stat().st_size > 0 and (run / "result.json").exists()


def test_ray_casting_paths_without_embreex(tmp_path):
    """Every ray query the package makes (analytic scenes, the simulator's concavity test and hull
    containment) with embreex and rtree blocked, against answers computed here with plain numpy."""
    r = _run("""
        import numpy as np, trimesh
        from llm_handover.grasping.analytic import box_scene
        from llm_handover.simulation.world import _concave_fraction, _convex_pieces
        from llm_handover.core.geometry import cast_rays
        sc = box_scene(extents=(0.05, 0.12, 0.06))
        assert len(sc.points_cam) > 300
        # every visible point lies on the box's surface (box centred at (0, 0, 0.03) in the world)
        P = sc.points_cam @ sc.cam2world[:3, :3].T + sc.cam2world[:3, 3] - [0, 0, 0.03]
        d = np.abs(np.abs(P) - [0.025, 0.06, 0.03]).min(axis=1)
        assert np.percentile(d, 99) < 0.0015, np.percentile(d, 99)
        shell = trimesh.creation.annulus(r_min=0.035, r_max=0.04, height=0.09, sections=48)
        solid = trimesh.creation.cylinder(radius=0.04, height=0.09, sections=48)
        assert _concave_fraction(shell) > 0.5 and _concave_fraction(solid) == 0.0
        assert len(_convex_pieces(shell)) > 4 and len(_convex_pieces(solid)) == 1
        # a ray straight down onto a unit-ish box hits its top face at the right distance; one beside misses
        box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
        t, tri = cast_rays(box.vertices, box.faces, [[0, 0, 1.0], [1.0, 1.0, 1.0]], [[0, 0, -1.0], [0, 0, -1.0]])
        assert abs(t[0] - 0.95) < 1e-6 and tri[0] >= 0 and np.isinf(t[1]) and tri[1] == -1
        print("ok")
    """, ("embreex", "rtree"), tmp_path, timeout=120)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-3000:]

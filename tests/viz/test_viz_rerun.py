"""``run --rerun FILE.rrd`` writes a recording the Rerun SDK loads back with every entity of the run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SRC = str(Path(__file__).resolve().parents[2] / "src")


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    from llm_handover.datasets import make_scene, write_generated_scene

    d = tmp_path_factory.mktemp("rr") / "scene"
    write_generated_scene(make_scene("mug", instance=0, pose=0, seed=3), d)
    return d


def test_run_writes_an_rrd_the_sdk_loads_back(scene_dir, tmp_path, capsys):
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from llm_handover.cli.main import main

    rrd = tmp_path / "out.rrd"
    rc = main(["run", "--scene", str(scene_dir), "--task", "hand me the mug, I want to drink", "--object", "mug",
               "--out", str(tmp_path / "run"), "--rerun", str(rrd), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    store = RrdReader(rrd).store()
    schema = store.schema()
    paths = set(schema.entity_paths())
    assert {"/world/camera", "/world/camera/image", "/world/camera/image/rgb", "/world/camera/image/depth",
            "/world/camera/cloud", "/world/camera/grasps/chosen", "/world/camera/grasps/chosen/gripper",
            "/world/handover/gripper"} <= paths
    parts = {p.rsplit("/", 1)[1] for p in paths if p.startswith("/world/camera/parts/")}
    assert doc["reasoning"]["human_grasp_part"] in parts and len(parts) >= 2
    n_candidates = len({p.split("/")[5] for p in paths if p.startswith("/world/camera/grasps/candidates/")})
    assert n_candidates >= 2
    kinds = set(schema.archetypes())
    assert {"rerun.archetypes.Image", "rerun.archetypes.DepthImage", "rerun.archetypes.Pinhole",
            "rerun.archetypes.Points3D", "rerun.archetypes.LineStrips3D", "rerun.archetypes.Transform3D"} <= kinds
    # the chosen grasp's transform is the run's grasp2cam
    import numpy as np

    rows = [c for c in store.stream() if c.entity_path == "/world/camera/grasps/chosen"]
    batch = rows[0].to_record_batch()
    col = next(n for n in batch.schema.names if n.endswith("Transform3D:translation"))
    t = np.asarray(batch.column(col).to_pylist()[0], float).reshape(3)
    assert np.allclose(t, np.asarray(doc["grasp"]["pose"])[:3, 3], atol=1e-6)


def test_rerun_missing_is_a_clear_error(scene_dir, tmp_path):
    code = textwrap.dedent(f"""
        import sys

        class NoRerun:  # rerun-sdk not installed, as far as this interpreter can tell
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] == "rerun":
                    raise ModuleNotFoundError("No module named 'rerun'", name="rerun")
                return None

        sys.meta_path.insert(0, NoRerun())
        from llm_handover.cli.main import main
        sys.exit(main(["run", "--scene", {str(scene_dir)!r}, "--task", "hand me the mug",
                       "--out", {str(tmp_path / "run")!r}, "--rerun"]))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=SRC))
    assert r.returncode != 0
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and "pip install 'llm-handover[rerun]'" in last, r.stderr[-2000:]
    assert not (tmp_path / "run" / "result.json").exists()  # failed before running the pipeline


def test_eval_handover_records_its_failed_pipeline_cases(scene_dir, tmp_path, monkeypatch):
    """``eval handover --rerun DIR``: every failed case's pipeline run becomes DIR/<scene>_<task>_<rule>.rrd;
    a success writes nothing. The simulation is replaced by a fixed verdict (the pipeline runs for real)."""
    pytest.importorskip("rerun")
    from llm_handover.evaluation import handover as H
    from llm_handover.pipeline import PipelineConfig, run_pipeline

    pair = next(p for p in H.hardware_pairs() if p.object == "mug")
    case = H.Case(pair=pair, scene_id="mug_s3", load=lambda: scene_dir)

    def fake_runner(case, loaded, on, cfg, kin, seed, record_dir, **kwargs):
        from llm_handover.io.scene import load_scene

        key = (case.scene_id, case.pair.task, seed, kwargs.get("parts_backend"))  # run_pipeline_case's key
        if key not in H._PIPELINE_CACHE:
            H._PIPELINE_CACHE[key] = run_pipeline(load_scene(loaded), H.task_text(case.pair), "mug",
                                                  PipelineConfig(seed=seed, write_artifacts=False))
        return H.Record(case.scene_id, pair.object, pair.task, pair.group, on, not on,
                        None if not on else "motion_failure")

    monkeypatch.setattr(H, "run_pipeline_case", fake_runner)
    monkeypatch.setattr(H, "build_cases", lambda *args, **kwargs: [case])
    rep = H.evaluate(mode="pipeline", per_task=1, pairs=[pair], rerun_dir=tmp_path / "rr")
    assert rep is not None
    written = sorted(p.name for p in (tmp_path / "rr").iterdir())
    assert written == [f"mug_s3_{pair.task.replace(' ', '_')}_constraints.rrd"]
    from rerun.chunk import RrdReader

    assert "/world/camera/grasps/chosen" in RrdReader(tmp_path / "rr" / written[0]).store().schema().entity_paths()

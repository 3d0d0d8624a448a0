"""Synthetic dataset generator: determinism, ground-truth bookkeeping, on-disk layout, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from llm_handover.cli.main import main
from llm_handover.core.catalog import CLASS_PARTS, CLASSES
from llm_handover.core.transforms import invert_transform, transform_points
from llm_handover.datasets import generate_dataset, make_scene
from llm_handover.datasets.generator import MIN_VISIBLE_PIXELS
from llm_handover.errors import InputError
from llm_handover.io.scene import load_dataset, load_scene


def _surface_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    import open3d as o3d

    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    return sc.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy()


def test_make_scene_is_deterministic_and_seed_dependent():
    a = make_scene("scissor", instance=1, pose=2, seed=3)
    b = make_scene("scissor", instance=1, pose=2, seed=3)
    assert np.array_equal(a.scene.frame.color, b.scene.frame.color)
    assert np.array_equal(a.scene.frame.depth_m, b.scene.frame.depth_m)
    assert np.array_equal(a.part_label_image, b.part_label_image)
    assert np.array_equal(a.gt_points_world, b.gt_points_world)
    assert a.meta == b.meta
    c = make_scene("scissor", instance=1, pose=2, seed=4)
    assert not np.array_equal(a.scene.frame.depth_m, c.scene.frame.depth_m)
    assert a.meta["params"] != c.meta["params"]  # another seed, another instance shape


def test_instances_differ_in_shape():
    lengths = {make_scene("hammer", instance=i).meta["params"]["length"] for i in range(3)}
    assert len(lengths) == 3
    assert all(0.25 <= v <= 0.35 for v in lengths)


@pytest.mark.parametrize("object_class", CLASSES)
def test_every_class_renders_with_consistent_ground_truth(object_class):
    gs = make_scene(object_class, instance=0, pose=0, seed=0)
    meta = gs.meta
    sc = gs.scene
    assert meta["object"] == object_class
    assert meta["parts"] == list(CLASS_PARTS[object_class])
    assert set(sc.part_masks) == set(CLASS_PARTS[object_class])
    H, W = sc.frame.shape
    obj = sc.object_mask.data
    assert obj.sum() > 800, "object too small in the image"
    # the object does not touch the image border (fully in view)
    assert not (obj[0].any() or obj[-1].any() or obj[:, 0].any() or obj[:, -1].any())
    union = np.zeros((H, W), bool)
    for name, m in sc.part_masks.items():
        assert not (m.data & union).any(), "part masks overlap"
        union |= m.data
        assert meta["part_visibility"][name] == m.area
        assert (name in meta["visible_parts"]) == (m.area >= MIN_VISIBLE_PIXELS)
    assert np.array_equal(union, obj)
    assert meta["visible_parts"], "no visible part at all"
    # depth: valid on most of the object, metres, matching the clean render within the noise
    d, clean = sc.frame.depth_m, gs.depth_clean_m
    ok = (d > 0) & obj
    assert ok.sum() > 0.6 * obj.sum()
    assert np.median(np.abs(d[ok] - clean[ok])) < 0.004
    # the object rests on the table: lowest GT point at z = 0, none below
    z = gs.gt_points_world[:, 2]
    assert z.min() > -1e-3 and z.min() < 5e-3


def test_gt_points_agree_with_masks_meshes_and_pose():
    gs = make_scene("mug", instance=2, pose=1)
    names = gs.gt_label_names
    intr = gs.scene.frame.intrinsics
    cam2world = gs.cam2world
    pc = transform_points(invert_transform(cam2world), gs.gt_points_world[gs.gt_visible])
    uv = np.round(intr.project(pc)).astype(int)
    labels = gs.gt_labels[gs.gt_visible]
    hit = gs.part_label_image[uv[:, 1], uv[:, 0]]
    assert np.mean(hit == labels) > 0.98  # visible points land in their own part's mask
    for i, n in enumerate(names):  # every point lies on its part's mesh (object frame)
        pts_obj = transform_points(invert_transform(gs.object2world), gs.gt_points_world[gs.gt_labels == i])
        assert _surface_distance(gs.part_meshes[n], pts_obj).max() < 1e-4
    frac = gs.meta["part_visible_fraction"]
    for i, n in enumerate(names):
        assert frac[n] == pytest.approx(gs.gt_visible[gs.gt_labels == i].mean(), abs=1e-4)


def test_hidden_part_is_bookkept_as_invisible():
    # find a pose where some part is not seen (a mug handle behind the body happens often)
    for inst in range(5):
        for pose in range(3):
            gs = make_scene("mug", instance=inst, pose=pose)
            hidden = [p for p in gs.meta["parts"] if p not in gs.meta["visible_parts"]]
            if hidden:
                p = hidden[0]
                assert gs.scene.part_masks[p].area < MIN_VISIBLE_PIXELS
                assert gs.meta["part_visibility"][p] == gs.scene.part_masks[p].area
                assert gs.meta["part_visible_fraction"][p] < 0.05
                return
    pytest.skip("no mug pose hides a part with this seed")


def test_bad_arguments_raise_typed_errors():
    with pytest.raises(InputError, match="unknown object class 'spray bottle'.*spraying bottle"):
        make_scene("spray bottle")
    with pytest.raises(InputError, match="instances and poses"):
        generate_dataset("/tmp/unused", instances=0)


def test_generate_dataset_layout_and_reload(tmp_path):
    dirs = generate_dataset(tmp_path, classes=["knife", "spraying bottle"], instances=1, poses=2, seed=5, workers=1)
    assert [d.name for d in dirs] == ["knife_00_p0", "knife_00_p1", "spraying_bottle_00_p0", "spraying_bottle_00_p1"]
    idx = json.loads((tmp_path / "index.json").read_text())
    assert idx["scenes"] == [d.name for d in dirs] and idx["n_scenes"] == 4
    scenes = list(load_dataset(tmp_path))
    assert len(scenes) == 4
    d = dirs[2]
    sc = load_scene(d)
    assert sc.object_name == "spraying bottle"
    assert set(sc.part_masks) == {"nozzle", "trigger", "body"}
    assert sc.frame.cam2world is not None
    assert sc.frame.intrinsics.width == 640 and sc.frame.intrinsics.height == 480
    assert 380 < sc.frame.intrinsics.fx < 395
    gt = np.load(d / "gt_points.npz")
    assert gt["points_world"].dtype == np.float32 and gt["points_world"].shape[1] == 3
    assert list(gt["label_names"]) == ["nozzle", "trigger", "body"]
    assert 2000 <= len(gt["labels"]) <= 6000
    # the part meshes in the object frame, placed by object2world, touch the GT points
    o2w = np.array(sc.meta["object2world"])
    body = trimesh.load(d / "meshes" / "body.ply")
    pts_obj = transform_points(invert_transform(o2w), gt["points_world"][gt["labels"] == 2][:40])
    assert _surface_distance(body, pts_obj).max() < 1e-4
    # the centre of mass the resting pose used reaches the simulation through meta.json
    from llm_handover.simulation import as_sim_object

    com = np.array(sc.meta["center_of_mass_object"])
    assert np.allclose(as_sim_object(d).com_object, com)
    assert np.allclose(com, make_scene("spraying bottle", instance=0, pose=0, seed=5).model.center_of_mass(), atol=1e-6)


def test_cli_generate_and_show(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(["dataset", "generate", "--out", str(out), "--classes", "spoon,toothbrush", "--instances", "1",
               "--poses", "1", "--seed", "2", "--workers", "1"])
    assert rc == 0
    assert "wrote 2 scenes" in capsys.readouterr().out
    rc = main(["dataset", "show", str(out), "--out", str(tmp_path / "sheet.png")])
    assert rc == 0 and (tmp_path / "sheet.png").stat().st_size > 10_000
    rc = main(["dataset", "generate", "--out", str(out), "--classes", "spork"])
    assert rc != 0
    assert "unknown object class 'spork'" in capsys.readouterr().err


def test_dataset_stats_counts_and_visibility(tmp_path, capsys):
    from llm_handover.datasets.stats import dataset_stats

    generate_dataset(tmp_path, classes=["mug", "pan"], instances=2, poses=2, seed=1, workers=2)
    st = dataset_stats(tmp_path)
    assert st["scenes"] == 8 and set(st["classes"]) == {"mug", "pan"}
    assert st["scenes_all_visible_parts_nonempty"] == 8
    assert st["classes"]["pan"]["part_visible_rate"]["body"] == 1.0
    assert 0 < st["classes"]["mug"]["object_pixels_min"] <= st["classes"]["mug"]["object_pixels_median"]
    assert main(["dataset", "stats", str(tmp_path)]) == 0
    assert "| mug | 4 |" in capsys.readouterr().out


def test_worker_count_and_class_order_do_not_change_the_files(tmp_path):
    a = generate_dataset(tmp_path / "a", classes=["mug", "stapler"], instances=1, poses=1, seed=3, workers=2)
    b = generate_dataset(tmp_path / "b", classes=["stapler", "mug"], instances=1, poses=1, seed=3, workers=1)
    by_name = {d.name: d for d in b}
    for d in a:
        for f in ("color.png", "depth.png", "parts/handle.png" if d.name.startswith("mug") else "parts/base.png"):
            assert (d / f).read_bytes() == (by_name[d.name] / f).read_bytes(), (d.name, f)

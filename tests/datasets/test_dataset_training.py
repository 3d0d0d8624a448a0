"""The learned part segmenter's training-set builder: families, label-preserving deformations, views, shards."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.catalog import CLASS_PARTS
from llm_handover.datasets import training as T
from llm_handover.errors import InputError


def test_every_class_has_families_and_one_held_out():
    assert set(T.FAMILIES) == set(CLASS_PARTS)
    for cls, fams in T.FAMILIES.items():
        assert len(fams) >= 4, cls
        assert T.HELDOUT_FAMILIES[cls] in fams
        assert T.HELDOUT_FAMILIES[cls] not in T.families_for(cls, "train")
        assert T.families_for(cls, "heldout") == [T.HELDOUT_FAMILIES[cls]]
    with pytest.raises(InputError):
        T.families_for("mug", "test")
    with pytest.raises(InputError):
        T.build_family_model("mug", "teapot", np.random.default_rng(0))


@pytest.mark.parametrize("cls", sorted(CLASS_PARTS))
def test_family_models_keep_their_parts(cls):
    for fam in T.FAMILIES[cls]:
        m = T.build_family_model(cls, fam, np.random.default_rng(5))
        assert list(m.parts) == list(CLASS_PARTS[cls])
        assert m.params["family"] == fam
        v = m.all_vertices()
        assert np.isfinite(v).all() and 0.02 < np.ptp(v, axis=0).max() < 0.6


def test_styles_and_stretch():
    m = T.build_family_model("hammer", "mallet", np.random.default_rng(1))
    assert m.params["head_style"] == "sledge"
    base = T.build_family_model("bottle", "standard", np.random.default_rng(2))
    long = T.apply_op(base, ("stretch", 2, "neck", 2.5, 2.5), np.random.default_rng(0))
    cap0 = T._part_vertices(base, "cap")[:, 2].min()
    cap1 = T._part_vertices(long, "cap")[:, 2].min()
    assert cap1 > cap0 + 0.005  # the cap rides up with the longer neck
    assert np.allclose(T._part_vertices(base, "body"), T._part_vertices(long, "body"))  # body below untouched


def test_closed_stapler_rests_on_its_base():
    from llm_handover.datasets.shapes import build_stapler

    for seed in range(4):
        m = build_stapler(np.random.default_rng(seed), closed=True)
        arm, base = T._part_vertices(m, "upper arm"), m.parts["base"][0].mesh.vertices
        slab = base[base[:, 0] > 0.03]  # the slab in front of the hinge post
        assert 0.0 <= arm[:, 2].min() - slab[:, 2].max() <= 0.0016  # gap 0-1.5 mm
        assert np.ptp(arm[:, 1]) >= 0.8 * np.ptp(base[:, 1])  # nearly as wide as the base
        assert abs(base[:, 0].max() - arm[:, 0].max()) <= 0.0045  # the nose near the base's front
        assert 0.12 <= slab[:, 2].max() / m.all_vertices()[:, 2].max() <= 0.33
    fam = T.build_family_model("stapler", "closed", np.random.default_rng(7))
    assert fam.params["family"] == "closed" and "global_scale" in fam.params and fam.params["gap"] <= 0.0015
    assert "closed" in T.families_for("stapler", "train") and "closed" not in T.families_for("stapler", "heldout")


def test_view_is_labelled_and_deterministic():
    def view():
        rng = np.random.default_rng(3)
        m = T.build_family_model("screwdriver", "phillips", rng)
        return T.render_training_view(m, rng, drop_strength=0.5)

    a, b = view(), view()
    assert a is not None and len(a.points_cam) >= 60
    assert np.array_equal(a.points_cam, b.points_cam) and np.array_equal(a.labels, b.labels)
    assert a.labels.min() >= 0 and a.labels.max() < 3
    assert 0.35 <= a.distance_m <= 1.6
    # the table plane: points lie above it (toward the camera), normals are unit and face the camera
    h = a.points_cam @ a.table_normal_cam + a.table_offset
    assert np.median(h) > 0
    assert np.allclose(np.linalg.norm(a.normals_cam, axis=1), 1, atol=1e-3)
    assert (np.einsum("ij,ij->i", a.normals_cam, a.points_cam) <= 1e-6).all()


def test_shards_round_trip(tmp_path):
    s = T.build_training_set(tmp_path, instances_per_class=1, views=1, seed=4, classes=["knife"], shard_size=1)
    assert s["views"] >= 1 and s["shards"] == s["views"]
    d = T.load_shards(sorted(tmp_path.glob("shard_*.npz")))
    assert len(d["offsets"]) == s["views"] + 1 and d["offsets"][-1] == len(d["points"]) == len(d["labels"])
    assert set(d["family"]) <= set(T.FAMILIES["knife"])


def test_collar_neck_is_as_wide_as_the_cap():
    base = T.build_family_model("bottle", "standard", np.random.default_rng(2))
    m = T.apply_op(base, ("collar", 1.0, 1.0), np.random.default_rng(0))
    r_neck = np.hypot(*T._part_vertices(m, "neck")[:, :2].T).max()
    r_cap = np.hypot(*T._part_vertices(m, "cap")[:, :2].T).max()
    assert abs(r_neck - r_cap) < 1e-6 and r_neck > np.hypot(*T._part_vertices(base, "neck")[:, :2].T).max()
    assert np.allclose(T._part_vertices(m, "body"), T._part_vertices(base, "body"))


def test_shoulder_neck_is_the_top_of_the_shoulder():
    base = T.build_family_model("bottle", "standard", np.random.default_rng(2))
    m = T.apply_op(base, ("shoulder-neck", 0.5, 0.5), np.random.default_rng(0))
    assert list(m.parts) == ["cap", "neck", "body"]
    body, neck, cap = (T._part_vertices(m, k) for k in ("body", "neck", "cap"))
    b0 = T._part_vertices(base, "body")
    # the neck is cut off the body's top: above the body, inside the body's outline, and the cap sits on it
    assert neck[:, 2].min() >= body[:, 2].max() - 1e-6
    assert abs(neck[:, 2].max() - b0[:, 2].max()) < 1e-6 and body[:, 2].max() < b0[:, 2].max() - 0.005
    assert np.hypot(*neck[:, :2].T).max() < np.hypot(*b0[:, :2].T).max()
    assert abs(cap[:, 2].min() - (neck[:, 2].max() - 0.0015)) < 1e-6
    tv = T.render_training_view(m, np.random.default_rng(1))
    assert tv is not None and np.bincount(tv.labels, minlength=3).min() > 0


def test_boss_pivot_is_a_flattened_ball():
    base = T.build_family_model("scissor", "office", np.random.default_rng(2))
    m = T.apply_op(base, ("boss", "pivot", (0.007, 0.007), (0.004, 0.004)), np.random.default_rng(0))
    v = T._part_vertices(m, "pivot")
    c0 = T._part_vertices(base, "pivot")
    assert np.allclose(v.mean(0), (c0.min(0) + c0.max(0)) / 2, atol=1e-6)
    assert np.allclose(np.ptp(v, axis=0), [0.014, 0.014, 0.008], atol=1e-3)


def test_families_filter(tmp_path):
    s = T.build_training_set(tmp_path, instances_per_class=1, views=1, seed=4, classes=["bottle", "knife"],
                             families=["shoulder-neck"])
    d = T.load_shards(sorted(tmp_path.glob("shard_*.npz")))
    assert s["instances"] == 1 and set(d["family"]) == {"shoulder-neck"}
    with pytest.raises(InputError):
        T.build_training_set(tmp_path, instances_per_class=1, views=1, classes=["knife"], families=["shoulder-neck"])

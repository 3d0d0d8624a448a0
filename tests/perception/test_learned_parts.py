"""The learned part segmenter: network shapes, numpy == torch, deterministic inference, a tiny overfit,
the ``learned`` backend contract and its geometric fallback."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.catalog import CLASS_PARTS, CLASSES
from llm_handover.errors import ConfigError, InputError
from llm_handover.perception import part_net as PN


def _random_net(arch: str, seed: int = 0) -> PN.PartNet:
    rng = np.random.default_rng(seed)
    fin = PN.N_FEATURES + (32 if arch == "edge" else 0)
    shapes = {"p1": (64, fin), "p2": (128, 64), "g": (256, 128), "c1": (128, 256), "c2": (len(CLASSES), 128),
              "s1": (128, 192), "s1g": (128, 256 + len(CLASSES)), "s2": (64, 128), "s3": (PN.MAX_PARTS, 64)}
    if arch == "edge":
        shapes["edge"] = (32, PN.N_FEATURES + 6)
    layers = {n: (rng.normal(0, 1 / np.sqrt(s[1]), s).astype(np.float32), rng.normal(0, 0.1, s[0]).astype(np.float32))
              for n, s in shapes.items()}
    return PN.PartNet(layers, {"arch": arch, "points": 128, "k": 8})


def _blob(n=900, seed=0):
    """A lying two-part rod on a table 0.5 m below the camera (camera looking straight down)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.1, 0.1, n)
    y = rng.uniform(-0.01, 0.01, n) * np.where(x > 0.05, 3, 1)
    z = 0.5 - rng.uniform(0, 0.02, n)
    pts = np.column_stack([x, y, z])
    nrm = np.tile([0.0, 0.0, -1.0], (n, 1))
    return pts, nrm, (x > 0.05).astype(int)


@pytest.mark.parametrize("arch", ["pointnet", "edge"])
def test_forward_shapes_and_masked_slots(arch):
    net = _random_net(arch)
    pts, nrm, _ = _blob()
    pred = PN.predict_parts(net, pts, nrm, np.array([0, 0, -1.0]), 0.5, "hammer")
    assert pred.labels.shape == (len(pts),) and pred.confidence.shape == (len(pts),)
    assert set(np.unique(pred.labels)) <= {0, 1}  # a 2-part class never gets slot 2
    assert pred.class_probs.shape == (12,) and abs(pred.class_probs.sum() - 1) < 1e-5
    assert np.all((pred.confidence >= 0.5 - 1e-6) & (pred.confidence <= 1 + 1e-6))
    F = PN.features_from_canonical(*PN.to_canonical(pts[:128], nrm[:128], np.array([0, 0, -1.0]), 0.5))
    assert F.shape == (128, PN.N_FEATURES) and F.dtype == np.float32


@pytest.mark.parametrize("arch", ["pointnet", "edge"])
def test_class_logits_are_the_forward_passes(arch):
    """The shape head alone (what grounding runs on every candidate) gives the forward pass's numbers."""
    net = _random_net(arch)
    pts, nrm, _ = _blob()
    F = PN.features_from_canonical(*PN.to_canonical(pts[:128], nrm[:128], np.array([0, 0, -1.0]), 0.5))
    _, full = net.forward(F, np.zeros(12, np.float32))
    assert np.array_equal(net.class_logits(F), full)


def test_inference_is_deterministic_and_pose_invariant():
    net = _random_net("pointnet", 3)
    pts, nrm, _ = _blob(seed=1)
    a = PN.predict_parts(net, pts, nrm, np.array([0, 0, -1.0]), 0.5, "knife", seed=0)
    b = PN.predict_parts(net, pts, nrm, np.array([0, 0, -1.0]), 0.5, "knife", seed=0)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.confidence, b.confidence)
    # the same object turned about the table normal: the canonical frame removes the turn
    t = 0.7
    Rz = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1.0]])
    c = np.array([0, 0, 0.5])
    pr = (pts - c) @ Rz.T + c
    r = PN.predict_parts(net, pr, nrm @ Rz.T, np.array([0, 0, -1.0]), 0.5, "knife", seed=0)
    assert np.mean(r.labels == a.labels) > 0.85  # up to the 3 mm voxel sample, which is camera-aligned


def test_canonical_frame_axes():
    pts, _, _ = _blob()
    R, o = PN.canonical_frame(pts, np.array([0, 0, -1.0]), 0.5)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert abs(abs(R[0, 0]) - 1) < 1e-3  # x along the rod
    assert np.allclose(R[2], [0, 0, -1])  # z up, toward the camera
    # origin on the object's support: the plane raised to the lowest points (1st percentile of the heights)
    h = 0.5 - pts[:, 2]
    assert abs((0.5 - o[2]) - np.percentile(h, PN.SUPPORT_PERCENTILE)) < 1e-9


def test_an_object_standing_above_the_fitted_plane_looks_as_on_it():
    """The real captures' objects stand 7 cm above the plane the table fit finds: the canonical frame
    starts at the object's support, so the features (height, size-normalised height) do not change."""
    pts, nrm, _ = _blob(seed=2)
    lifted = pts - np.array([0, 0, 0.07])  # 7 cm closer to the (top-down) camera
    F0 = PN.features_from_canonical(*PN.to_canonical(pts, nrm, np.array([0, 0, -1.0]), 0.5))
    F1 = PN.features_from_canonical(*PN.to_canonical(lifted, nrm, np.array([0, 0, -1.0]), 0.5))
    assert np.allclose(F0[:, [0, 1, 2, 9, 10, 11]], F1[:, [0, 1, 2, 9, 10, 11]], atol=1e-5)
    P, _, _ = PN.to_canonical(lifted, nrm, np.array([0, 0, -1.0]), 0.5)
    assert PN.half_extent(P)[2] < 0.025  # the 2 cm rod, not 9 cm


def test_classify_object_api():
    net = _random_net("pointnet", 1)
    pts, nrm, _ = _blob()
    cls, conf, probs = PN.classify_object(pts, nrm, np.array([0, 0, -1.0]), 0.5, net=net)
    assert cls in CLASSES and set(probs) == set(CLASSES)
    assert conf == pytest.approx(max(probs.values())) and sum(probs.values()) == pytest.approx(1.0, abs=1e-5)
    with pytest.raises(InputError):
        PN.classify_object(pts[:5], nrm[:5], np.array([0, 0, -1.0]), 0.5, net=net)


def test_npz_round_trip(tmp_path):
    net = _random_net("edge", 2)
    net.to_npz(tmp_path / "n.npz")
    back = PN.load_part_net(tmp_path / "n.npz")
    pts, nrm, _ = _blob()
    F = PN.features_from_canonical(*PN.to_canonical(pts[:128], nrm[:128], np.array([0, 0, -1.0]), 0.5))
    oh = PN.class_onehot("plier")
    assert np.allclose(net.forward(F, oh)[0], back.forward(F, oh)[0], atol=1e-6)
    with pytest.raises(InputError, match="train_part_segmenter"):
        PN.load_part_net(tmp_path / "missing.npz")


def test_shipped_parameters_are_small_and_load():
    assert PN.DEFAULT_WEIGHTS.is_file(), "the trained parameters ship with the package"
    assert PN.DEFAULT_WEIGHTS.stat().st_size < 20e6
    net = PN.load_part_net()
    assert net.arch in ("pointnet", "edge") and net.n_points >= 64


def test_inference_runs_without_torch(tmp_path):
    """The shipped network runs on numpy alone: torch blocked in a fresh interpreter."""
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    code = textwrap.dedent("""
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("torch", "onnxruntime"):
                    raise ImportError("blocked: " + name)
                return None
        sys.meta_path.insert(0, Block())
        import numpy as np
        from llm_handover.perception.part_net import load_part_net, predict_parts
        rng = np.random.default_rng(0)
        pts = np.column_stack([rng.uniform(-0.1, 0.1, 500), rng.uniform(-0.01, 0.01, 500), 0.5 - rng.uniform(0, 0.02, 500)])
        nrm = np.tile([0.0, 0.0, -1.0], (500, 1))
        pred = predict_parts(load_part_net(), pts, nrm, np.array([0, 0, -1.0]), 0.5, "screwdriver", dense=1024)
        assert "torch" not in sys.modules
        print("ok", len(pred.labels))
    """)
    src = Path(__file__).resolve().parents[2] / "src"
    r = subprocess.run([sys.executable, "-c", code], env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"}, check=False,
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("ok 500"), r.stderr[-2000:]


# ------------------------------------------------------------------------------------------------ torch
torch = pytest.importorskip("torch", reason="torch (the training extra) is not installed")


@pytest.mark.parametrize("arch", ["pointnet", "edge"])
def test_numpy_forward_equals_torch(arch):
    from llm_handover.perception import part_net_train as T

    torch.manual_seed(0)
    m = T.TorchPartNet(arch, k=8)
    m.train()
    F = torch.randn(4, 64, PN.N_FEATURES)
    oh = torch.zeros(4, 12)
    oh[:, 3] = 1
    for _ in range(3):  # move the batch-norm running statistics away from their initial values
        m(F, oh)
    m.eval()
    with torch.no_grad():
        lt, ct = m(F[:1], oh[:1])
    net = m.export({"points": 64})
    ln, cn = net.forward(F[0].numpy(), oh[0].numpy())
    assert np.allclose(lt[0].numpy(), ln, atol=1e-4) and np.allclose(ct[0].numpy(), cn, atol=1e-4)


@pytest.mark.parametrize("arch", ["pointnet", "edge"])
def test_torch_model_from_an_exported_one_computes_the_same(arch):
    """Fine-tuning starts from the exported (BN-folded) parameters: the rebuilt torch model, its batch
    norms frozen, computes what the numpy forward pass computes, and exports back to the same network."""
    from llm_handover.perception import part_net_train as T

    net = _random_net(arch, 5)
    m = T.TorchPartNet.from_exported(net)
    m.train()
    T.freeze_batchnorm(m)
    m.drop.eval()
    F = torch.randn(1, 128, PN.N_FEATURES)
    oh = torch.zeros(1, 12)
    oh[0, 5] = 1
    with torch.no_grad():
        lt, ct = m(F, oh)
    ln, cn = net.forward(F[0].numpy(), oh[0].numpy())
    assert np.allclose(lt[0].numpy(), ln, atol=1e-4) and np.allclose(ct[0].numpy(), cn, atol=1e-4)
    back = m.export(dict(net.config))
    assert all(np.allclose(back.layers[k][0], net.layers[k][0], atol=1e-6) for k in net.layers)


def test_tiny_overfit_reaches_high_accuracy():
    """A handful of rendered objects: the network must fit their part labels within seconds."""
    from llm_handover.datasets.training import build_family_model, render_training_view
    from llm_handover.perception import part_net_train as T

    views = []
    for k, (cls, fam) in enumerate([("hammer", "claw"), ("screwdriver", "flat"), ("mug", "round"), ("knife", "chef")]):
        rng = np.random.default_rng(k)
        tv = None
        while tv is None:
            tv = render_training_view(build_family_model(cls, fam, rng), rng, max_distractors=0)
        views.append(tv)
    from llm_handover.perception.cloud import voxel_downsample

    vs = T.ViewSet([v.points_cam.astype(float) for v in views], [v.normals_cam.astype(float) for v in views],
                   [v.labels.astype(int) for v in views], [voxel_downsample(v.points_cam, 0.003)[0] for v in views],
                   np.stack([np.r_[v.table_normal_cam, v.table_offset] for v in views]),
                   np.array([CLASSES.index(v.object_class) for v in views]), np.array(["x"] * len(views)))
    torch.manual_seed(0)
    torch.set_num_threads(1)
    model = T.TorchPartNet("pointnet")
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    batches = [tuple(map(torch.from_numpy, T.make_batch(vs, np.arange(len(vs)), 64, rng, augment=False))) for _ in range(4)]
    for it in range(60):
        F, Y, C, OH, _ = batches[it % len(batches)]
        logits, cls = model(F, OH)
        loss = torch.nn.functional.cross_entropy(logits.reshape(-1, 3), Y.reshape(-1)) + torch.nn.functional.cross_entropy(cls, C)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    net = model.export({"points": 64})
    accs = []
    for v in views:
        pred = PN.predict_parts(net, v.points_cam, v.normals_cam, v.table_normal_cam, v.table_offset, v.object_class)
        accs.append(np.mean(pred.labels == v.labels))
    assert min(accs) > 0.8 and np.mean(accs) > 0.9, accs


# ------------------------------------------------------------------------------------------------ backend
@pytest.fixture(scope="module")
def gen_scene():
    from llm_handover.datasets import make_scene

    return make_scene("hammer", instance=0, pose=0, seed=0)


def _objseg(gs):
    from llm_handover.perception.object_segmentation import object_from_mask

    return object_from_mask(gs.scene.frame, gs.scene.object_mask)


def test_learned_backend_contract(gen_scene):
    from llm_handover.perception.parts import PART_SEGMENTERS, make_part_segmenter

    assert "learned" in PART_SEGMENTERS
    seg = make_part_segmenter("learned")
    objseg = _objseg(gen_scene)
    parts = seg.segment(gen_scene.scene.frame, objseg, "hammer", ["handle", "head"])
    assert parts and {p.name for p in parts} <= {"handle", "head"}
    union = np.zeros(gen_scene.scene.frame.shape, int)
    for p in parts:
        assert p.source == "learned" and 0 < p.score <= 1
        union += p.mask.data
    assert union.max() == 1  # disjoint
    assert np.array_equal(union.astype(bool), objseg.mask.data)  # they tile the object mask
    assert seg.last_info["predicted_class"] in CLASSES and "fallback" not in seg.last_info
    again = seg.segment(gen_scene.scene.frame, objseg, "hammer", ["handle", "head"])
    assert all(np.array_equal(a.mask.data, b.mask.data) for a, b in zip(parts, again))


def test_learned_backend_falls_back_to_geometric(gen_scene):
    from llm_handover.perception.parts import make_part_segmenter

    objseg = _objseg(gen_scene)
    seg = make_part_segmenter("learned")
    parts = seg.segment(gen_scene.scene.frame, objseg, "mallet", ["grip", "head"])  # not a trained class
    assert "not a trained class" in seg.last_info["fallback"]
    assert all(p.source.startswith("geometric") and "fallback:" in p.source for p in parts)
    seg = make_part_segmenter("learned", min_confidence=1.0)  # no prediction is that sure
    parts = seg.segment(gen_scene.scene.frame, objseg, "hammer", list(CLASS_PARTS["hammer"]))
    assert "confidence" in seg.last_info["fallback"] and all("fallback:" in p.source for p in parts)
    with pytest.raises(ConfigError):
        make_part_segmenter("learned", bogus=1)


def test_island_cleanup_relabels_stray_blobs_only():
    from llm_handover.perception.learned_parts import clean_label_islands

    # a rod on a 2 mm grid: part 0 for x < 0.06, part 1 beyond; a stray blob of 1 inside part 0 and a
    # separate small cluster of 1 far away (not linked to anything: kept)
    g = np.arange(0, 0.1, 0.002)
    xx, yy = np.meshgrid(g, np.arange(0, 0.01, 0.002))
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, 0.5)])
    far = np.column_stack([np.full(4, 0.3), np.arange(4) * 0.002, np.full(4, 0.5)])
    pts = np.vstack([pts, far])
    lab = np.r_[(xx.ravel() >= 0.06).astype(int), np.ones(4, int)]
    blob = (np.abs(pts[:, 0] - 0.02) < 0.003) & (pts[:, 1] < 0.004)
    lab[blob] = 1
    out, n = clean_label_islands(pts, lab, 0.05, voxel_m=0.002, link_m=0.0029)
    assert n == blob.sum() and (out[blob] == 0).all()
    assert (out[~blob] == lab[~blob]).all()  # the far cluster and both real parts stay as they were
    # the largest piece of a label is never an island, however small
    lab2 = np.zeros(len(pts), int)
    lab2[blob] = 1
    assert clean_label_islands(pts, lab2, 0.2, voxel_m=0.002, link_m=0.0029)[1] == 0


def test_learned_backend_island_option(gen_scene):
    from llm_handover.perception.parts import make_part_segmenter

    objseg = _objseg(gen_scene)
    seg = make_part_segmenter("learned", min_island_share=0.02)
    parts = seg.segment(gen_scene.scene.frame, objseg, "hammer", ["handle", "head"])
    assert parts and seg.last_info["island_points_relabelled"] >= 0
    union = sum(p.mask.data.astype(int) for p in parts)
    assert union.max() == 1 and np.array_equal(union.astype(bool), objseg.mask.data)
    with pytest.raises(ConfigError):
        make_part_segmenter("learned", min_island_share=0.7)


def test_scan_training_views(shared_ext):
    """Training views of a labelled real scan: size-jittered copies, labels of the scan's parts."""
    from llm_handover.datasets.real_scans import LABELS_FILE
    from llm_handover.datasets.training import _scan_views

    views = _scan_views(("ycb_knife", str(shared_ext), str(LABELS_FILE), 1, 1, 0, 512))
    assert len(views) == 1
    v = views[0]
    assert v["family"] == "ycb_knife" and v["cls"] == CLASSES.index("knife")
    assert 60 <= len(v["points"]) <= 512 and set(np.unique(v["labels"])) == {0, 1}  # handle and blade

"""Train the instance-boundary net (``perception/boundary_net.npz``, :mod:`llm_handover.perception.boundary_net`).

Data recipe (seeds no evaluation uses; the merge model's pairs come from other seeds, so the net never
saw the scenes its feature is fitted on):

    llm-handover dataset generate --clutter --scenes 100 --seed 7100 --out data/c7100   # and 7200, 7300
    PYTHONPATH=src python3 scripts/train_boundary_net.py data/c7100 data/c7200 data/c7300 \
        [--steps 2500] [--channels 16] [--out src/llm_handover/perception/boundary_net.npz]

(the shipped net: those defaults. A 32-channel net, 5000 steps on seeds 7100-7600, was trained and
measured, not shipped: docs/clutter.md, "A 32-channel boundary net")

Per scene: the depth segmenter's step 1 (table plane, above-table pixels at half resolution), the
inputs of ``boundary_inputs`` and the targets of ``boundary_targets`` from ``instances.png`` (cropped
to the above-table pixels' bounding box). Training: random 64x64 crops (half of them centred on an
object-object boundary), batch 8, Adam (lr 3e-3, cosine to 0), binary cross-entropy over the pixels
of objects above the table, boundary pixels weighted ``--pos-weight``; torch on ``--threads`` CPU threads (1),
seed 0. The last ``--val`` scenes are held out: their per-edge precision / recall at 0.5 is printed.
Needs torch (``pip install -e .[train]``).
"""

from __future__ import annotations

import argparse
import subprocess
import time
from pathlib import Path

import numpy as np

from llm_handover.datasets.clutter import read_instance_image
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.boundary_net import (
    INPUT_CHANNELS,
    OUTPUTS,
    BoundaryNet,
    boundary_inputs,
    boundary_targets,
)
from llm_handover.perception.object_segmentation import DepthSegmenter

DILATIONS = (1, 2, 4, 8, 4, 1)
CROP = 64


def scene_arrays(d: Path, margin: int = 24) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(inputs, targets, weights) of one scene folder, cropped to its above-table pixels (+ margin)."""
    sc = load_scene(d)
    gt = read_instance_image(d)
    if gt is None:
        gt = sc.object_mask.data.astype(np.int32)
    cl = DepthSegmenter().clusters(sc.frame)
    st = cl.stride
    above = cl.labels > 0
    g = gt[::st, ::st][: above.shape[0], : above.shape[1]]
    x = boundary_inputs(sc.frame, cl)
    y, m = boundary_targets(g, above)
    rr, cc = np.nonzero(above)
    if not len(rr):
        return None
    r0, r1 = max(rr.min() - margin, 0), min(rr.max() + margin + 1, above.shape[0])
    c0, c1 = max(cc.min() - margin, 0), min(cc.max() + margin + 1, above.shape[1])
    sl = np.s_[:, r0:r1, c0:c1]
    return x[sl].astype(np.float16), y[sl].astype(np.uint8), m[sl].astype(np.uint8)


def build_model(channels: int):
    import torch.nn as nn

    layers: list = []
    cin = len(INPUT_CHANNELS)
    for d in DILATIONS:
        layers += [nn.Conv2d(cin, channels, 3, padding=d, dilation=d), nn.ReLU()]
        cin = channels
    layers.append(nn.Conv2d(cin, len(OUTPUTS), 1))
    return nn.Sequential(*layers)


def to_numpy_net(model) -> BoundaryNet:
    import torch.nn as nn

    convs = [m for m in model if isinstance(m, nn.Conv2d)]
    return BoundaryNet([(c.weight.detach().numpy(), c.bias.detach().numpy(), int(c.dilation[0])) for c in convs])


def sample_batch(data: list, rng: np.random.Generator, batch: int, crop: int = CROP):
    xs, ys, ms = [], [], []
    for _ in range(batch):
        x, y, m = data[rng.integers(len(data))]
        H, W = x.shape[1:]
        pos = np.argwhere(y.max(axis=0) > 0)
        if len(pos) and rng.random() < 0.5:
            r, c = pos[rng.integers(len(pos))]
            r0, c0 = r - crop // 2 + rng.integers(-16, 17), c - crop // 2 + rng.integers(-16, 17)
        else:
            r0, c0 = rng.integers(0, max(H - crop, 0) + 1), rng.integers(0, max(W - crop, 0) + 1)
        r0 = int(np.clip(r0, 0, max(H - crop, 0)))
        c0 = int(np.clip(c0, 0, max(W - crop, 0)))
        sl = np.s_[:, r0:r0 + crop, c0:c0 + crop]
        xx, yy, mm = (np.zeros((a.shape[0], crop, crop), np.float32) for a in (x, y, m))
        h, w = x[sl].shape[1:]
        xx[:, :h, :w], yy[:, :h, :w], mm[:, :h, :w] = x[sl], y[sl], m[sl]
        if rng.random() < 0.5:  # a left-right flip: normal_x changes sign, step_right moves one pixel
            xx, yy, mm = xx[:, :, ::-1].copy(), yy[:, :, ::-1].copy(), mm[:, :, ::-1].copy()
            xx[0] *= -1
            xx[5, :, :-1] = xx[5, :, 1:].copy()
            xx[5, :, -1] = 0
        xs.append(xx)
        ys.append(yy)
        ms.append(mm)
    return np.stack(xs), np.stack(ys), np.stack(ms)


def train_steps(model, data: list, rng: np.random.Generator, steps: int, batch: int, crop: int, lr: float,
                pos_weight: float, log_every: int = 0) -> float:
    """Adam with a cosine schedule on random crops of ``data``; the loss: binary cross-entropy over the
    weighted pixels, boundary pixels ``pos_weight`` times. Returns the last loss."""
    import torch

    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)
    t0 = time.perf_counter()
    loss = torch.zeros(())
    for step in range(steps):
        x, y, m = (torch.from_numpy(v.astype(np.float32)) for v in sample_batch(data, rng, batch, crop))
        w = m * (1 + (pos_weight - 1) * y)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(model(x), y, reduction="none")
        loss = (bce * w).sum() / w.sum().clamp(min=1)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if log_every and (step % log_every == 0 or step == steps - 1):
            print(f"step {step}: loss {loss.item():.4f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return float(loss.item())


def edge_scores(net: BoundaryNet, data: list) -> dict:
    """Per-edge precision / recall / accuracy at 0.5 on held-out scenes (the edges the loss counts)."""
    tp = fp = fn = tn = 0
    for x, y, m in data:
        p = net.logits(x.astype(np.float32)) >= 0.0  # probability >= 0.5
        t, w = y.astype(bool), m.astype(bool)
        tp += int((p & t & w).sum())
        fp += int((p & ~t & w).sum())
        fn += int((~p & t & w).sum())
        tn += int((~p & ~t & w).sum())
    return {"precision": round(tp / max(tp + fp, 1), 3), "recall": round(tp / max(tp + fn, 1), 3),
            "accuracy": round((tp + tn) / max(tp + fp + fn + tn, 1), 4), "positives": tp + fn, "edges": tp + fp + fn + tn}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", nargs="+", type=Path)
    ap.add_argument("--steps", type=int, default=2500)
    ap.add_argument("--channels", type=int, default=16)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--pos-weight", type=float, default=3.0)
    ap.add_argument("--val", type=int, default=20, help="hold out the last N scenes")
    ap.add_argument("--limit", type=int, default=None, help="at most N scenes per set")
    ap.add_argument("--time-steps", action="store_true", help="time 10 steps and stop")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "src/llm_handover/perception/boundary_net.npz")
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip(), flush=True)
    t0 = time.perf_counter()
    data = []
    for root in a.data:
        for d in dataset_scene_dirs(root)[: a.limit]:
            arr = scene_arrays(d)
            if arr is not None:
                data.append(arr)
    val, train = data[-a.val:] if a.val else [], data[: len(data) - a.val] if a.val else data
    t_data = time.perf_counter() - t0
    print(f"{len(train)} training / {len(val)} held-out scenes; data {t_data:.0f} s", flush=True)
    model = build_model(a.channels)
    steps = 10 if a.time_steps else a.steps
    t1 = time.perf_counter()
    train_steps(model, train, rng, steps, a.batch, CROP, lr=3e-3, pos_weight=a.pos_weight, log_every=250)
    t_train = time.perf_counter() - t1
    if a.time_steps:
        print(f"{t_train / steps * 1000:.0f} ms per step")
        return
    net = to_numpy_net(model)
    scores = edge_scores(net, val) if val else {}
    meta = (f"sets {[str(p.name) for p in a.data]}, {len(train)} scenes, steps {steps}, channels {a.channels}, "
            f"dilations {list(DILATIONS)}, batch {a.batch}, crop {CROP}, pos_weight {a.pos_weight}; held-out {scores}")
    net.save(a.out, meta)
    print(f"held-out edges {scores}; training {t_train:.0f} s, total {time.perf_counter() - t0:.0f} s; "
          f"wrote {a.out} ({a.out.stat().st_size / 1e3:.0f} kB)")
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())


if __name__ == "__main__":
    main()

"""Contact sheet of a dataset: thumbnails of the colour images with the ground-truth part masks overlaid
in distinct colours (part 1 red, part 2 green, part 3 blue, in catalog order), captioned with the scene id
and the visible parts."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from llm_handover.core.progress import progress as progress_bar
from llm_handover.errors import InputError
from llm_handover.io.scene import dataset_scene_dirs, load_scene

PART_COLORS = np.array([[230, 40, 40], [40, 200, 60], [50, 90, 240], [240, 200, 30], [200, 60, 220]], np.float32)


def overlay_parts(color: np.ndarray, part_masks: list[np.ndarray], alpha: float = 0.35) -> np.ndarray:
    """Colour image with each part mask tinted and outlined in its colour."""
    img = color.astype(np.float32).copy()
    for k, m in enumerate(part_masks):
        if m is None or not m.any():
            continue
        c = PART_COLORS[k % len(PART_COLORS)]
        img[m] = img[m] * (1 - alpha) + c * alpha
        edge = m & ~(np.roll(m, 1, 0) & np.roll(m, -1, 0) & np.roll(m, 1, 1) & np.roll(m, -1, 1))
        img[edge] = c
    return np.clip(img, 0, 255).astype(np.uint8)


def _crop_box(mask: np.ndarray, shape: tuple[int, int], aspect: float, margin: float = 0.35) -> tuple[int, int, int, int]:
    H, W = shape
    if mask is None or not mask.any():
        return 0, 0, W, H
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    cy, cx = (rows[0] + rows[-1]) / 2, (cols[0] + cols[-1]) / 2
    h = (rows[-1] - rows[0] + 1) * (1 + margin)
    w = (cols[-1] - cols[0] + 1) * (1 + margin)
    h = max(h, w / aspect, 60)
    w = h * aspect
    x0 = int(np.clip(cx - w / 2, 0, max(W - w, 0)))
    y0 = int(np.clip(cy - h / 2, 0, max(H - h, 0)))
    return x0, y0, int(min(x0 + w, W)), int(min(y0 + h, H))


def contact_sheet(dataset_dir: str | os.PathLike, out_png: str | os.PathLike, max_scenes: int = 180,
                  cols: int = 12, thumb: tuple[int, int] = (200, 150), crop: bool = True, alpha: float = 0.35,
                  classes: list[str] | None = None) -> Path:
    """Write a PNG grid of (at most ``max_scenes``) scenes; returns its path."""
    dirs = dataset_scene_dirs(dataset_dir)
    if classes:
        want = {c.replace("_", " ") for c in classes}
        dirs = [d for d in dirs if any(d.name.startswith(c.replace(" ", "_") + "_") for c in want)]
    dirs = dirs[:max_scenes]
    if not dirs:
        raise InputError(f"dataset {dataset_dir} has no scenes to show")
    tw, th = thumb
    cap = 26
    rows = (len(dirs) + cols - 1) // cols
    sheet = Image.new("RGB", (cols * tw, rows * (th + cap)), (30, 30, 30))
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default()
    for i, d in enumerate(progress_bar(dirs, total=len(dirs), desc="dataset show", unit="scene")):
        sc = load_scene(d)
        parts = list(sc.meta.get("parts", sc.part_masks.keys()))
        masks = [sc.part_masks[p].data if p in sc.part_masks else None for p in parts]
        img = overlay_parts(np.asarray(sc.frame.color), masks, alpha) if alpha > 0 else np.asarray(sc.frame.color)
        om = sc.object_mask.data if sc.object_mask is not None else None
        if crop:
            x0, y0, x1, y1 = _crop_box(om, img.shape[:2], tw / th)
            img = img[y0:y1, x0:x1]
        t = Image.fromarray(img).resize((tw, th), Image.BILINEAR)
        r, c = divmod(i, cols)
        sheet.paste(t, (c * tw, r * (th + cap)))
        vis = sc.meta.get("visible_parts", parts)
        inst = sc.meta.get("instance", "")
        label = f"{sc.meta.get('object', '?')} {inst}/{sc.meta.get('pose', '')}" if isinstance(inst, int) else f"{inst}/{sc.meta.get('pose', '')}"
        draw.text((c * tw + 3, r * (th + cap) + th + 1), label, fill=(255, 255, 255), font=font)
        x = c * tw + 3
        for k, p in enumerate(parts):
            col = tuple(int(v) for v in PART_COLORS[k % len(PART_COLORS)])
            txt = p if p in vis else f"({p})"
            draw.text((x, r * (th + cap) + th + 13), txt, fill=col, font=font)
            x += int(draw.textlength(txt, font=font)) + 6
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out

"""``handover.gif`` is read back: every frame is there and shows for ``GIF_FRAME_MS`` (not 0 ms)."""

from __future__ import annotations

import numpy as np
from PIL import Image

from llm_handover.simulation.record import GIF_FRAME_MS, FrameRecorder


def test_gif_frame_delays_are_read_back(tmp_path):
    rec = FrameRecorder.__new__(FrameRecorder)
    rng = np.random.default_rng(0)
    rec.frames = [(f"f{i}", rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)) for i in range(4)]
    rec.save(tmp_path)
    with Image.open(tmp_path / "handover.gif") as im:
        assert im.n_frames == 4
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(im.info["duration"])
        assert im.info.get("loop") == 0
    assert delays == [GIF_FRAME_MS] * 4 and GIF_FRAME_MS >= 100

"""Grounding on single-object scenes: the object asked for, and a class the scene does not show.

Per scene of a generated set (``dataset generate``, one object each), ``perception.locate_target`` is
asked for the scene's object (right: the single-object mask is returned) and for one known class it is
not (chosen by the scene's index among the others; right: ``ObjectNotFoundError``), each with the
default ``GroundingConfig`` and with ``lone_object_check`` off (the paper's assumption: the one object on
the table is the one asked for), side by side on the same scenes.

    PYTHONPATH=src python3 benchmarks/bench_grounding_single.py DATA_DIR [--limit N]
"""

from __future__ import annotations

import argparse
import json
import subprocess
from collections import Counter

from llm_handover.core.catalog import CLASSES
from llm_handover.errors import HandoverError
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.grounding import GroundingConfig, locate_target


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data")
    ap.add_argument("--limit", type=int, default=None)
    a = ap.parse_args()
    variants = {"default": GroundingConfig(), "lone_object_check=False": GroundingConfig(lone_object_check=False)}
    out: dict[str, Counter] = {v: Counter() for v in variants}
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())
    for i, d in enumerate(dataset_scene_dirs(a.data)[: a.limit]):
        sc = load_scene(d)
        name = sc.meta["object"]
        others = [c for c in CLASSES if c != name]
        for v, cfg in variants.items():
            for asked, what in ((name, "present"), (others[i % len(others)], "absent")):
                try:
                    _, g = locate_target(sc.frame, asked, config=cfg)
                    res = "taken"
                except HandoverError as e:
                    res = type(e).__name__
                out[v][f"{what}: {res}"] += 1
                if (what == "present") != (res == "taken"):
                    print(f"{d.name}: {v} asked {asked!r} ({what}) -> {res}", flush=True)
    print(json.dumps({v: dict(sorted(c.items())) for v, c in out.items()}, indent=1))
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())


if __name__ == "__main__":
    main()

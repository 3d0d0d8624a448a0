"""Re-record the golden values (``tests/pipeline/golden/values.json`` and ``masks.npz``).

    PYTHONPATH=$PWD/src python tests/pipeline/golden/record.py

Run it only for an intentional change of behaviour under the pinned configuration of ``cases.py``, and
say in the commit message which change moved which values and why. It refuses to record without the real
captures (``../shared/ext/real_rgbd``, or ``LLM_HANDOVER_SHARED_EXT``) unless ``--allow-missing-real``,
which keeps the recorded real values as they are.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cases as C  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--allow-missing-real", action="store_true")
    args = ap.parse_args(argv)
    old_values = json.loads(C.VALUES.read_text()) if C.VALUES.exists() else {}
    old_masks = dict(np.load(C.MASKS)) if C.MASKS.exists() else {}
    values: dict = {}
    masks: dict[str, np.ndarray] = {}
    for case in C.cases():
        scene = C.load_case_scene(case)
        if scene is None:
            if not args.allow_missing_real:
                sys.stderr.write(f"{case.key}: {C.SHARED_EXT} has no such capture; set LLM_HANDOVER_SHARED_EXT "
                                 "or pass --allow-missing-real\n")
                return 2
            if case.key in old_values:
                values[case.key] = old_values[case.key]
                masks.update({k: v for k, v in old_masks.items() if k.split("|")[0] == case.key})
            continue
        v, m = C.run_case(case, scene)
        values[case.key] = v
        masks.update(C.pack_masks(case.key, m))
        sys.stdout.write(f"{case.key}: grasp on {v['robot_grasp_part']}, {len(v['part_names'])} parts\n")
    C.VALUES.write_text(json.dumps(values, indent=1) + "\n")
    np.savez_compressed(C.MASKS, **masks)
    sys.stdout.write(f"wrote {C.VALUES} and {C.MASKS} ({len(values)} cases)\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

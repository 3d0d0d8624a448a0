"""Latency of Task Reasoning per reasoner backend (medians, with the machine load).

    python3 benchmarks/bench_reasoning.py [--reasoner offline,offline+smollm2,llamacpp] [--repeats 5]

Runs the paper's 16 object-task pairs and the task-reading dev pairs (``reasoning_pairs_task.json``,
split ``taskdev``: instrument phrases, conditions, French/German/Spanish, ...) ``--repeats`` times per
backend (model backends: once) and prints cold (first call in a fresh process, includes imports/regex
compilation or model load; once for an English and once for a German task, which loads simplemma's
German dictionary) and warm latency medians, side by side. Timings are not asserted anywhere.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time


def _cold_ms(reasoner: str, task: str = "cut") -> float:
    code = (
        "import time; t=time.perf_counter();"
        "from llm_handover.reasoning.task import reason_about_task;"
        f"reason_about_task('knife',{task!r},None,{reasoner!r});"
        "print((time.perf_counter()-t)*1000)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reasoner", default="offline")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    from llm_handover.core.catalog import PAPER_PAIRS
    from llm_handover.llm.reasoner import make_reasoner
    from llm_handover.reasoning.task import reason_about_task

    from llm_handover.evaluation.reasoning import load_pairs

    sets = {
        "paper 16": [(p.object, p.task, None) for p in PAPER_PAIRS],
        "task-reading dev": [(p.object, p.task, list(p.parts) if p.parts else None)
                             for p in load_pairs() if p.split == "taskdev"],
    }
    print(f"uptime: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}  (cpus: {os.cpu_count()})")
    for name in [n.strip() for n in args.reasoner.split(",") if n.strip()]:
        cold = _cold_ms(name)
        cold_de = _cold_ms(name, "Ich schneide das Brot")
        print(f"{name:18s} cold (new process, first call): English {cold:8.1f} ms | German {cold_de:8.1f} ms")
        r = make_reasoner(name, cache=False)
        reps = args.repeats if name == "offline" else 1
        for label, pairs in sets.items():
            lat = []
            for _ in range(reps):
                for obj, task, parts in pairs:
                    t0 = time.perf_counter()
                    reason_about_task(obj, task, parts, r)
                    lat.append(time.perf_counter() - t0)
            print(
                f"{name:18s} {label:17s} warm median {statistics.median(lat) * 1000:8.2f} ms"
                f" | p90 {sorted(lat)[int(0.9 * (len(lat) - 1))] * 1000:8.2f} ms | max {max(lat) * 1000:8.1f} ms"
                f" | n={len(lat)} | model calls {r.n_calls}"
            )
    print(f"uptime after: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

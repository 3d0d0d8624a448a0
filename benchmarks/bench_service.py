"""Load benchmark of ``llm-handover serve``: warm latency p50/p95/p99 and throughput at 1, 2 and 4
concurrent clients, on freshly generated scenes and on the real captures (``../shared/ext/real_rgbd``, or
``$LLM_HANDOVER_SHARED_EXT/real_rgbd``),
for each worker count asked for, side by side in one run, with the machine load printed.

    PYTHONPATH=$PWD/src python3 benchmarks/bench_service.py                    # in-process, workers 1 and 2
    PYTHONPATH=$PWD/src python3 benchmarks/bench_service.py --workers 1 --clients 1 --requests 12

Each variant starts its own service on 127.0.0.1 (a free port, embedded defaults, warm-up on), waits
until it is ready, sends every scene once (not counted: each class's first-call costs), then for each
scene set and client count sends ``--requests`` handovers round-robin over the scenes from that many
client threads (bounded: ``--requests`` in all and ``--max-s`` seconds per level). Latency is the
client's wall time per request (upload, decode, pipeline, answer); ``cpu`` is the worker process's CPU
time per request (all its threads), the number that does not grow with other processes' load.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("LLM_HANDOVER_SHARED_EXT", REPO.parent / "shared" / "ext")) / "real_rgbd"
REAL_TASKS = {
    "mug": ("mug", "Give me the mug, I would like to drink some water."),
    "pan": ("pan", "Hand me the pan, I want to cook."),
    "spatula": ("whisk", "Hand me the whisk, I want to whisk eggs."),  # spat_1 shows a whisk (ext README)
}
GEN_CLASSES = ("hammer", "mug", "knife", "screwdriver", "spoon", "bottle")


def load_avg() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = (len(xs) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def generated_scenes(out: Path, seed: int) -> list[dict]:
    from llm_handover.cli.demo import _DEFAULT_TASKS
    from llm_handover.datasets import make_scene
    from llm_handover.io import save_scene
    from llm_handover.io.scene import Scene

    scenes = []
    for i, cls in enumerate(GEN_CLASSES):
        sc = make_scene(cls, instance=i % 5, pose=i % 3, seed=seed).scene
        d = save_scene(Scene(frame=sc.frame), out / cls.replace(" ", "_"))
        scenes.append({"name": cls, "dir": d, "object": cls, "task": _DEFAULT_TASKS[cls]})
    return scenes


def real_scenes() -> list[dict]:
    if not REAL.is_dir():
        return []
    out = []
    for d in sorted(REAL.iterdir()):
        meta = json.loads((d / "meta.json").read_text()) if (d / "meta.json").exists() else {}
        obj, task = REAL_TASKS.get(meta.get("object", ""), (meta.get("object", "object"), "Hand it to me."))
        out.append({"name": d.name, "dir": d, "object": obj, "task": task})
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_service(workers: int, cfg_dir: Path, log_path: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    cfg = cfg_dir / f"serve_w{workers}.json"
    cfg.write_text(json.dumps({"service": {"workers": workers, "max_queue": 64, "warmup_simulate": False,
                                           "deadline_s": 120}}))
    env = {**os.environ, "PYTHONPATH": str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("LLM_HANDOVER_API_TOKEN", None)
    fh = open(log_path, "wb")
    proc = subprocess.Popen([sys.executable, "-m", "llm_handover.cli.main", "serve", "--port", str(port),
                             "--config", str(cfg)], env=env, stdout=fh, stderr=subprocess.STDOUT)
    return proc, f"http://127.0.0.1:{port}"


def server_timing(header: str) -> dict[str, float]:
    out = {}
    for item in header.split(","):
        name, _, dur = item.strip().partition(";dur=")
        try:
            out[name] = float(dur)
        except ValueError:
            continue
    return out


def run_level(client, scenes: list[dict], n_clients: int, n_requests: int, max_s: float) -> dict:
    """``n_requests`` handovers from ``n_clients`` threads, round-robin over ``scenes``; bounded in time."""
    from llm_handover.client import ServiceRequestError

    end = time.monotonic() + max_s
    lat, pipe, cpu, errors = [], [], [], []
    counter = iter(range(n_requests))
    import threading

    lock = threading.Lock()

    def worker() -> None:
        while time.monotonic() < end:
            with lock:
                i = next(counter, None)
            if i is None:
                return
            s = scenes[i % len(scenes)]
            t0 = time.perf_counter()
            try:
                r = client.handover_scene_raw(s)
            except ServiceRequestError as e:
                errors.append(f"{s['name']}: {e.type}")
                continue
            lat.append((time.perf_counter() - t0) * 1e3)
            st = server_timing(r.headers.get("server-timing", ""))
            pipe.append(st.get("pipeline", float("nan")))
            cpu.append(st.get("worker_cpu", float("nan")))

    t0 = time.perf_counter()
    with cf.ThreadPoolExecutor(n_clients) as ex:
        for f in [ex.submit(worker) for _ in range(n_clients)]:
            f.result()
    wall = time.perf_counter() - t0
    return {"n": len(lat), "errors": errors, "p50": percentile(lat, 0.5), "p95": percentile(lat, 0.95),
            "p99": percentile(lat, 0.99), "throughput": len(lat) / wall if wall > 0 else 0.0,
            "pipeline_p50": statistics.median(pipe) if pipe else float("nan"),
            "cpu_p50": statistics.median(cpu) if cpu else float("nan"), "load": load_avg()}


class RawClient:
    """HandoverClient that also returns the HTTP response (for the Server-Timing header)."""

    def __init__(self, url: str, n: int):
        import httpx

        self.http = httpx.Client(base_url=url, timeout=180, limits=httpx.Limits(max_connections=n + 2))
        self.cache: dict[str, tuple] = {}

    def handover_scene_raw(self, s: dict):
        from llm_handover.client import HandoverClient, _frame_parts

        d = Path(s["dir"])
        key = str(d)
        if key not in self.cache:
            self.cache[key] = _frame_parts(d / "color.png", d / "depth.png", d / "intrinsics.json",
                                           d / "camera_pose.json" if (d / "camera_pose.json").exists() else None)
        files, data = self.cache[key]
        r = self.http.post("/v1/handover", files=files, data={**data, "task": s["task"], "object": s["object"]})
        HandoverClient._json(r)  # raises ServiceRequestError on an error answer
        return r


def run_inprocess(sets: dict[str, list[dict]], n_requests: int, max_s: float) -> list[dict]:
    """Variant ``workers 0``: each request is ``load_frame`` + ``run_pipeline`` in this process (warm, one
    client): what the service adds is the difference."""
    from llm_handover.io import load_frame
    from llm_handover.llm import make_reasoner
    from llm_handover.pipeline import PipelineConfig, run_pipeline

    cfg, reasoner = PipelineConfig(write_artifacts=False), make_reasoner(None)

    def one(s: dict) -> tuple[float, float]:
        d = Path(s["dir"])
        t0, c0 = time.perf_counter(), time.process_time()
        frame = load_frame(d / "color.png", d / "depth.png", d / "intrinsics.json",
                           d / "camera_pose.json" if (d / "camera_pose.json").exists() else None)
        run_pipeline(frame, s["task"], s["object"], cfg, reasoner=reasoner)
        return (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3

    rows = []
    for scenes in sets.values():  # first-call costs, not counted
        for s in scenes:
            one(s)
    for name, scenes in sets.items():
        end, lat, cpu, t_start = time.monotonic() + max_s, [], [], time.perf_counter()
        for i in range(n_requests):
            if time.monotonic() > end:
                break
            a, b = one(scenes[i % len(scenes)])
            lat.append(a)
            cpu.append(b)
        wall = time.perf_counter() - t_start
        r = {"workers": 0, "set": name, "clients": 1, "n": len(lat), "errors": [], "p50": percentile(lat, 0.5),
             "p95": percentile(lat, 0.95), "p99": percentile(lat, 0.99), "throughput": len(lat) / wall,
             "pipeline_p50": float("nan"), "cpu_p50": statistics.median(cpu), "load": load_avg()}
        rows.append(r)
        print(f"in-process {name:9s} n {r['n']:3d}  p50 {r['p50']:6.0f}  p95 {r['p95']:6.0f}  p99 {r['p99']:6.0f} ms  "
              f"cpu p50 {r['cpu_p50']:5.0f} ms  ({r['load']})", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="0,1,2",
                    help="worker counts to compare; 0 = the same requests in this process, no HTTP (default 0,1,2)")
    ap.add_argument("--clients", default="1,2,4", help="concurrent clients (default 1,2,4)")
    ap.add_argument("--requests", type=int, default=18, help="requests per level (default 18)")
    ap.add_argument("--max-s", type=float, default=180.0, help="time bound per level in seconds (default 180)")
    ap.add_argument("--seed", type=int, default=2026, help="seed of the generated scenes (use a fresh one)")
    ap.add_argument("--out", type=Path, default=None, help="also write the results as JSON here")
    args = ap.parse_args(argv)
    workers = [int(x) for x in args.workers.split(",")]
    clients = [int(x) for x in args.clients.split(",")]

    tmp = Path(tempfile.mkdtemp(prefix="bench_service_"))
    sets = {"generated": generated_scenes(tmp / "gen", args.seed), "real": real_scenes()}
    sets = {k: v for k, v in sets.items() if v}
    print(f"# bench_service: {', '.join(f'{k} {len(v)} scenes' for k, v in sets.items())}; seed {args.seed}; "
          f"workers {workers}; clients {clients}; {args.requests} requests per level")
    print(f"# start: {load_avg()}")
    rows = []
    if 0 in workers:  # the same work without HTTP: load the files, run the warm pipeline, in this process
        rows += run_inprocess(sets, args.requests, args.max_s)
    for w in [w for w in workers if w > 0]:
        proc, url = start_service(w, tmp, tmp / f"serve_w{w}.log")
        try:
            from llm_handover.client import HandoverClient

            with HandoverClient(url) as hc:
                hc.wait_ready(timeout_s=600)
                info = hc.info()
            print(f"# workers={w}: warm in {max(info.warmup_ms.values()) / 1e3:.1f} s ({load_avg()})")
            client = RawClient(url, max(clients))
            for scenes in sets.values():  # each class's first request once, not counted
                for s in scenes:
                    try:
                        client.handover_scene_raw(s)
                    except Exception as e:  # noqa: BLE001 - reported with the level's errors
                        print(f"#   warm pass {s['name']}: {e}")
            for name, scenes in sets.items():
                for c in clients:
                    r = run_level(client, scenes, c, args.requests, args.max_s)
                    rows.append({"workers": w, "set": name, "clients": c, **r})
                    print(f"workers {w}  {name:9s} clients {c}  n {r['n']:3d}  p50 {r['p50']:6.0f}  p95 {r['p95']:6.0f}  "
                          f"p99 {r['p99']:6.0f} ms  {r['throughput']:5.2f} req/s  pipeline p50 {r['pipeline_p50']:5.0f} ms  "
                          f"cpu p50 {r['cpu_p50']:5.0f} ms  errors {len(r['errors'])}  ({r['load']})", flush=True)
        finally:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
    print(f"# end: {load_avg()}")
    print("\n| workers | scenes | clients | n | p50 ms | p95 ms | p99 ms | req/s | pipeline p50 ms | worker CPU p50 ms | load (1 min) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['workers']} | {r['set']} | {r['clients']} | {r['n']} | {r['p50']:.0f} | {r['p95']:.0f} | "
              f"{r['p99']:.0f} | {r['throughput']:.2f} | {r['pipeline_p50']:.0f} | {r['cpu_p50']:.0f} | "
              f"{r['load'].split()[2]} |")
    errs = sorted({e for r in rows for e in r["errors"]})
    if errs:
        print("errors:", "; ".join(errs))
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())

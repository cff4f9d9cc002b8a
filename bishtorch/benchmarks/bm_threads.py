"""Thread benchmark: the matching and the segmenter with 1 and 2 CPU threads, quiet and under a background load.

Run ``bishtorch bench threads`` or ``python -m bishtorch.benchmarks.bm_threads``; writes
``experiments/benchmarks/threads.json``. Each setting runs in its own child process (the OpenMP wait policy is
read when the runtime starts, so it cannot change inside one process):

* ``wait``: ``default`` (OpenMP's own policy) or ``passive`` (``OMP_WAIT_POLICY=PASSIVE``, ``KMP_BLOCKTIME=0``);
* ``load``: ``quiet`` (nothing added; the machine's own load average is recorded) or ``busy`` (one busy-loop
  process per core, started by the parent before the child and stopped after it, bounded in time).

Per child and thread count (1, 2): the median wall time of 40 x 600 image matching (``image_distance`` with
prepared bank slabs, render-like synthetic silhouettes) and of one segmenter ``predict`` (procedural clouds:
3 categories, 3 bank objects each, 1 test object, Pi1 at 256 px). The question it answers: which thread count
is never slower than one thread (:mod:`bishtorch.threads`).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys

from bishtorch.benchmarks.common import time_fn, write_result

WAITS = ("default", "passive")
LOADS = ("quiet", "busy")
THREADS = (1, 2)
BUSY_CODE = "import sys, time\nend = time.time() + float(sys.argv[1])\nwhile time.time() < end:\n    pass\n"


# --- child: measure in this process ---------------------------------------------------------------------------
def _matching(tiny: bool):
    import torch

    from bishtorch.ops.image_distance import image_distance, prepare_slabs
    from bishtorch.ops.slabs import cut_slabs_hv
    from bishtorch.testing.samples import blob_batch

    T, M = (8, 40) if tiny else (40, 600)
    test = cut_slabs_hv(torch.from_numpy(blob_batch(T, seed=100)), 10)
    bank = cut_slabs_hv(torch.from_numpy(blob_batch(M, seed=200)), 5)
    bh, bv = prepare_slabs(bank.h), prepare_slabs(bank.v)
    return lambda: image_distance(test.h, test.v, bh, bv)


def _segmenter(tiny: bool):
    from bishtorch.data.procedural import make_object
    from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels
    from bishtorch.pipeline.render import RenderCfg
    from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg

    surfels = SurfelCfg(method="sample", num_points=600 if tiny else 3000, half_diagonal_m=None, radius_rule="knn")
    cats, per = (("cup", "hammer"), 2) if tiny else (("cup", "hammer", "jug"), 4)
    clouds = [mesh_to_surfels(make_object(c, s, f"{c}_{s}"), surfels) for c in cats for s in range(per)]
    cfg = SegmenterCfg(render=RenderCfg(image_size=64 if tiny else 256))
    seg = BishSegmenter.build([c for c in clouds if not c.name.endswith("_0")], cfg)
    test = clouds[0]
    return lambda: seg.predict(test)


def child(repeats: int, tiny: bool) -> dict:
    from bishtorch.threads import set_cpu_threads, thread_state

    work = {"matching": _matching(tiny), "segmenter": _segmenter(tiny)}
    out = {}
    for n in THREADS:
        set_cpu_threads(n)
        out[str(n)] = {name: time_fn(fn, repeats=repeats)["median_s"] for name, fn in work.items()}
        out[str(n)]["state"] = thread_state()
    return out


# --- parent: one child per (wait, load) -----------------------------------------------------------------------
def _run_child(wait: str, load: str, repeats: int, tiny: bool, busy_s: float) -> dict:
    from bishtorch.threads import passive_wait_env

    env = passive_wait_env() if wait == "passive" else {k: v for k, v in os.environ.items()
                                                         if k not in ("OMP_WAIT_POLICY", "KMP_BLOCKTIME")}
    env["PYTHONPATH"] = os.pathsep.join([os.getcwd(), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    busy = []
    if load == "busy":
        busy = [subprocess.Popen([sys.executable, "-c", BUSY_CODE, str(busy_s)]) for _ in range(os.cpu_count() or 1)]
    try:
        before = os.getloadavg()
        cmd = [sys.executable, "-m", "bishtorch.benchmarks.bm_threads", "--child", "--repeats", str(repeats)]
        proc = subprocess.run(cmd + (["--tiny"] if tiny else []), env=env, capture_output=True, text=True,
                              timeout=busy_s + 60)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    if proc.returncode:
        raise RuntimeError(f"child {wait}/{load} failed:\n{proc.stderr[-3000:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"load_average_before": list(before), "busy_processes": len(busy), "threads": res}


def _merge_rounds(runs: list[dict]) -> dict:
    """Per setting: the median over rounds of each time; the load averages of every round."""
    out = {"load_average_before": [r["load_average_before"] for r in runs], "busy_processes": runs[0]["busy_processes"],
           "threads": {}}
    for n in THREADS:
        t = {w: statistics.median(r["threads"][str(n)][w] for r in runs) for w in ("matching", "segmenter")}
        t["rounds_s"] = {w: [r["threads"][str(n)][w] for r in runs] for w in ("matching", "segmenter")}
        t["state"] = runs[0]["threads"][str(n)]["state"]
        out["threads"][str(n)] = t
    return out


def run(repeats: int = 5, tiny: bool = False, busy_s: float = 300.0, rounds: int = 2) -> dict:
    runs = {f"{w}/{ld}": [] for w in WAITS for ld in LOADS}
    for _ in range(rounds):  # the settings interleaved, round after round (the machine's load drifts)
        for wait in WAITS:
            for load in LOADS:
                runs[f"{wait}/{load}"].append(_run_child(wait, load, repeats, tiny, busy_s))
    table = {k: _merge_rounds(v) for k, v in runs.items()}
    ratios = {k: {w: v["threads"]["2"][w] / v["threads"]["1"][w] for w in ("matching", "segmenter")}
              for k, v in table.items()}
    return {"workloads": {"matching": "8 x 40" if tiny else "40 x 600 (K_t 10 / K_d 5, 256 px)",
                          "segmenter": "procedural, 2 x 2 objects, 64 px" if tiny else
                          "procedural, 3 categories x 3 bank objects, Pi1 256 px, one predict"},
            "repeats": repeats, "rounds": rounds, "cpu_count": os.cpu_count(), "settings": table,
            "ratio_2_over_1_threads": ratios,
            "never_slower_than_1_thread": {str(n): all(
                v["threads"][str(n)][w] <= 1.05 * v["threads"]["1"][w] for v in table.values()
                for w in ("matching", "segmenter")) for n in THREADS}}


def _summary(res: dict) -> str:
    lines = [f"{'wait/load':<18} {'thr':>3} {'matching s':>11} {'segmenter s':>12}  load avg before"]
    for k, v in res["settings"].items():
        for n in THREADS:
            t = v["threads"][str(n)]
            lines.append(f"{k:<18} {n:>3} {t['matching']:>11.4f} {t['segmenter']:>12.4f}  "
                         + " ".join(f"{la[0]:.2f}" for la in v["load_average_before"]))
    lines.append(f"never slower than 1 thread: {res['never_slower_than_1_thread']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu", help="CPU only (thread pools)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--tiny", action="store_true", help="small workloads (a smoke run)")
    p.add_argument("--rounds", type=int, default=2, help="times every setting runs (interleaved); medians")
    p.add_argument("--busy-seconds", type=float, default=300.0, help="upper bound of each background load")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        print(json.dumps(child(a.repeats, a.tiny)))
        return 0
    if a.device != "cpu":
        print(f"--device {a.device}: this benchmark runs on the CPU only (thread pools); measuring on cpu",
              file=sys.stderr)
    res = run(a.repeats, a.tiny, a.busy_seconds, a.rounds)
    path = write_result("threads", res, device="cpu")
    print(_summary(res))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

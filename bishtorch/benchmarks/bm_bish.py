"""Benchmark of the BiSH matching kernels: row distance, slab cutting, 40 x 600 image matching.

Run ``python -m bishtorch.benchmarks.bm_bish [--threads N] [--device cpu]``; writes
``experiments/benchmarks/bish_matching.json``. Each kernel is timed for the fast path and for its
``_naive`` twin; the naive twins run on a subset and are extrapolated per pair (stated in the JSON).

Workloads (fixed seeds): ``blobs``, render-like synthetic silhouettes (ellipses, bars, holes, gaps,
ragged edges) from ``tests.ops.test_slabs.blob_batch``; ``golden``, when the golden vectors are
present, the PSB renders stored there, cycled with flips and shifts to 40 test and 600 bank images.
Reference: the released C++ matches 40 test views (K_t = 10) against 600 bank images (K_d = 5) in
1.79 s on one core (bish_spec.md section 10.6).
"""

import argparse
import os
import statistics
import time

import numpy as np
import torch

from bishtorch import paths
from bishtorch._reference.hausdorff import row_distance_naive
from bishtorch._reference.slab_dp import slab_dp_naive
from bishtorch._reference.slabs import cut_slabs_naive
from bishtorch.benchmarks.common import time_fn, write_result
from bishtorch.ops.hausdorff import pairwise_row_distance_runs, row_distance, row_features
from bishtorch.ops.image_distance import image_distance, prepare_slabs
from bishtorch.ops.slabs import cut_slabs, cut_slabs_hv
from bishtorch.testing.samples import blob_batch
from bishtorch.threads import set_cpu_threads

CPP_MATCH_S = 1.79  # released C++, 40 x 600, one core (spec 10.6)
CPP_CUT_HV_S = (0.0037, 0.0042)  # released C++ (-O2, one core), slab cutting h + v of one image, measured range
T_TEST, M_BANK, K_T, K_D = 40, 600, 10, 5


def _timer_once(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def cpu_time(fn, repeats: int = 7) -> float:
    """Median process CPU time of ``fn`` (all threads): on a machine shared with other jobs, wall time
    also counts the time the scheduler gives to others; CPU time is what an idle machine would see."""
    fn()
    ts = []
    for _ in range(repeats):
        t = time.process_time()
        fn()
        ts.append(time.process_time() - t)
    return sorted(ts)[len(ts) // 2]


def golden_silhouettes(n: int, seed: int) -> np.ndarray | None:
    """``[n, 256, 256]`` PSB renders from the golden sets (flipped / shifted copies), or None."""
    root = paths.golden_dir()
    sils = []
    for rel, keys in (("distances/distances.npz", ("test_sil", "data_sil")), ("slabs/slabs.npz", ("sil",))):
        if (root / rel).is_file():
            z = np.load(root / rel)
            kinds = z["kind"] if "kind" in z.files else None
            for k in keys:
                s = z[k]
                sils.append(s if kinds is None or k != "sil" else s[kinds == "psb"])
    if not sils:
        return None
    base = np.concatenate(sils)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        g = base[rng.integers(len(base))]
        if rng.random() < 0.5:
            g = g[:, ::-1]
        out.append(np.roll(g, (int(rng.integers(-6, 7)), int(rng.integers(-6, 7))), (0, 1)))
    return np.ascontiguousarray(np.stack(out))


def bench_rows(sil: np.ndarray, device) -> dict:
    """Per-pair row distance: run-based all-pairs, dense batched pairs, naive brute force."""
    rng = np.random.default_rng(0)
    rows = sil.reshape(-1, sil.shape[-1])
    rows = rows[rows[:, 1:-1].any(1)]
    A = torch.from_numpy(rows[rng.choice(len(rows), 400)]).to(device)
    B = torch.from_numpy(rows[rng.choice(len(rows), 3000)]).to(device)
    fa, fb = row_features(A), row_features(B)
    runs = time_fn(lambda: pairwise_row_distance_runs(fa, fb), device=device, repeats=5)
    Ap = torch.from_numpy(rows[rng.choice(len(rows), 1000)]).to(device)
    Bp = B[:1000]
    dense = time_fn(lambda: row_distance(Ap, Bp), device=device, repeats=5)
    An, Bn = A[:100].cpu().numpy(), B[:100].cpu().numpy()
    naive = _timer_once(lambda: [row_distance_naive(a, b) for a, b in zip(An, Bn, strict=True)])
    per = {"runs_all_pairs": runs["median_s"] / (400 * 3000), "dense_pairs": dense["median_s"] / 1000,
           "naive": naive / 100}
    return {"per_pair_s": per, "naive_pairs_timed": 100,
            "speedup_runs_vs_naive": per["naive"] / per["runs_all_pairs"],
            "speedup_dense_vs_naive": per["naive"] / per["dense_pairs"]}


def _per_image(fns: dict, imgs, repeats: int) -> dict:
    """Per function of ``fns``: the median over images of the median wall and process-CPU time of ``fn(img)``
    over ``repeats``; the functions are interleaved call by call (same load for all)."""
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for img in imgs:
        w = {k: [] for k in fns}
        c = {k: [] for k in fns}
        for fn in fns.values():
            fn(img)
        for _ in range(repeats):
            for k, fn in fns.items():
                t, p = time.perf_counter(), time.process_time()
                fn(img)
                w[k].append(time.perf_counter() - t)
                c[k].append(time.process_time() - p)
        for k in fns:
            wall[k].append(statistics.median(w[k]))
            cpu[k].append(statistics.median(c[k]))
    return {k: {"median_s": statistics.median(wall[k]), "median_cpu_s": statistics.median(cpu[k]),
                "max_s": max(wall[k]), "images": len(imgs)} for k in fns}


def bench_cut(sil: np.ndarray, device, n_images: int = 20, repeats: int = 5, naive_images: int = 2) -> dict:
    """Slab cutting (K_t): the numba kernel (default), the Python path (``backend="python"``) and the naive
    twin ``cut_slabs_naive``.

    Per image: median over ``n_images`` images of the median over ``repeats`` calls, horizontal only (``h``)
    and both directions (``hv``), the backends interleaved. 40 views: ``cut_slabs_hv`` of the whole batch,
    median over ``repeats``. The naive twin runs on ``naive_images`` images (h and v), its 40-view time is
    extrapolated from its per-image h+v median. The result of every naive call is compared. Reference: the
    released C++ cuts one image (h + v) in 3.7-4.2 ms on this CPU (-O2, one core).
    """
    imgs = [torch.from_numpy(sil[i]).to(device) for i in range(min(n_images, len(sil)))]
    backends = ("numba", "python")
    per = _per_image({**{f"h_{b}": (lambda x, b=b: cut_slabs(x, K_T, backend=b)) for b in backends},
                      **{f"hv_{b}": (lambda x, b=b: cut_slabs_hv(x, K_T, backend=b)) for b in backends}},
                     imgs, repeats)
    batch_t = torch.from_numpy(sil[:T_TEST]).to(device)
    batch = {b: time_fn(lambda b=b: cut_slabs_hv(batch_t, K_T, backend=b), device=device, repeats=repeats)
             for b in backends}
    batch_cpu = {b: cpu_time(lambda b=b: cut_slabs_hv(batch_t, K_T, backend=b), repeats=repeats) for b in backends}
    naive_h, naive_hv, same = [], [], True
    for i in range(min(naive_images, len(sil))):
        t = time.perf_counter()
        nh = cut_slabs_naive(sil[i], K_T)
        t_h = time.perf_counter() - t
        nv = cut_slabs_naive(sil[i].T, K_T)
        naive_h.append(t_h)
        naive_hv.append(time.perf_counter() - t)
        for b in backends:
            fh, fv = cut_slabs_hv(torch.from_numpy(sil[i]).to(device), K_T, backend=b)
            for s, ref in ((fh, nh), (fv, nv)):
                n = int(s.n)
                same &= list(zip(s.start[:n].tolist(), s.end[:n].tolist(), s.rep[:n].tolist(), strict=True)) == ref
    nh_s, nhv_s = statistics.median(naive_h), statistics.median(naive_hv)
    h, hv = per["h_numba"], per["hv_numba"]
    out = {"fast_h_s": h["median_s"], "fast_h_cpu_s": h["median_cpu_s"], "fast_h_max_s": h["max_s"],
           "fast_hv_s": hv["median_s"], "fast_hv_cpu_s": hv["median_cpu_s"], "fast_hv_max_s": hv["max_s"],
           "fast_hv_40_views_s": batch["numba"]["median_s"], "fast_hv_40_views_iqr_s": batch["numba"]["iqr_s"],
           "fast_hv_40_views_cpu_s": batch_cpu["numba"], "per_image_images": h["images"], "repeats": repeats,
           "python_path": {"h_s": per["h_python"]["median_s"], "hv_s": per["hv_python"]["median_s"],
                           "hv_cpu_s": per["hv_python"]["median_cpu_s"],
                           "hv_40_views_s": batch["python"]["median_s"], "hv_40_views_cpu_s": batch_cpu["python"]},
           "speedup_numba_vs_python_hv": per["hv_python"]["median_s"] / hv["median_s"],
           "naive_h_s": nh_s, "naive_hv_s": nhv_s, "naive_hv_40_views_extrapolated_s": nhv_s * T_TEST,
           "naive_images_timed": len(naive_h), "speedup_h": nh_s / h["median_s"],
           "speedup_hv": nhv_s / hv["median_s"], "naive_equals_fast": bool(same),
           "cpp_hv_per_image_s": list(CPP_CUT_HV_S),
           "speedup_vs_cpp_hv": [c / hv["median_s"] for c in CPP_CUT_HV_S],
           "target_hv_per_image_s": 0.0008, "target_40_views_s": 0.15}
    return out


def bench_match(test_sil: np.ndarray, bank_sil: np.ndarray, device, naive_pairs=(2, 3)) -> dict:
    """40 x 600 matching with prepared bank slabs (fast), without preparation, dense, naive subset."""
    th, tv = cut_slabs_hv(torch.from_numpy(test_sil).to(device), K_T)
    bh, bv = cut_slabs_hv(torch.from_numpy(bank_sil).to(device), K_D)
    pbh, pbv = prepare_slabs(bh), prepare_slabs(bv)
    fast = time_fn(lambda: image_distance(th, tv, pbh, pbv), device=device, repeats=9)
    fast_cpu = cpu_time(lambda: image_distance(th, tv, pbh, pbv)) if device.type == "cpu" else None
    unprepared = time_fn(lambda: image_distance(th, tv, bh, bv), device=device, repeats=3)
    dense_t = time_fn(lambda: image_distance(th, tv, bh, bv, method="dense"), device=device,
                      warmup=0, repeats=1)
    r = image_distance(th, tv, pbh, pbv)
    rd = image_distance(th, tv, bh, bv, method="dense")
    nt, nb = naive_pairs
    t0 = time.perf_counter()
    Dn = np.zeros((nt, nb), dtype=np.int64)
    for t in range(nt):
        for s in range(nb):
            for a, b in ((th, bh), (tv, bv)):
                m, n = int(a.n[t]), int(b.n[s])
                C = [[row_distance_naive(a.line[t, i].cpu().numpy(), b.line[s, j].cpu().numpy())
                      for j in range(n)] for i in range(m)]
                Dn[t, s] += slab_dp_naive(C, m, n)
    naive_pair = (time.perf_counter() - t0) / (nt * nb)
    pairs = len(test_sil) * len(bank_sil)
    return {
        "fast_prepared_bank_s": fast["median_s"], "fast_prepared_bank_iqr_s": fast["iqr_s"],
        "fast_prepared_bank_cpu_s": fast_cpu,
        "fast_including_bank_preparation_s": unprepared["median_s"], "dense_s": dense_t["median_s"],
        "naive_per_pair_s": naive_pair, "naive_pairs_timed": nt * nb,
        "naive_extrapolated_s": naive_pair * pairs,
        "speedup_fast_vs_naive": naive_pair * pairs / fast["median_s"],
        "speedup_fast_vs_dense": dense_t["median_s"] / fast["median_s"],
        "speedup_fast_vs_cpp": CPP_MATCH_S / fast["median_s"],
        "exact_fast_equals_dense": bool((r.D == rd.D).all()),
        "exact_fast_equals_naive_subset": bool((r.D[:nt, :nb].cpu().numpy() == Dn).all()),
        "argmin_equal": bool((r.D.argmin(1) == rd.D.argmin(1)).all()),
        "n_test_slabs_mean": [float(th.n.double().mean()), float(tv.n.double().mean())],
        "n_bank_slabs_mean": [float(bh.n.double().mean()), float(bv.n.double().mean())],
    }


def run(device: str = "cpu", tiny: bool = False) -> dict:
    """Time every kernel on every available workload; returns the JSON payload. ``tiny``: 4 x 20 images at
    64 px, one repeat (a smoke run of the same code)."""
    device = torch.device(device)
    T, M, size = (4, 20, 64) if tiny else (T_TEST, M_BANK, 256)
    workloads = {"blobs": (blob_batch(T, size, size, seed=100), blob_batch(M, size, size, seed=200))}
    g = None if tiny else golden_silhouettes(T + M, seed=1)
    if g is not None:
        workloads["golden"] = (g[:T], g[T:])
    out = {"threads": torch.get_num_threads(), "cpp_reference_match_s": CPP_MATCH_S,
           "load_average_at_start": list(os.getloadavg()), "tiny": tiny,
           "workload": f"{T} test (K_t={K_T}) x {M} bank (K_d={K_D}), {size} x {size}", "results": {}}
    cut_kw = dict(n_images=2, repeats=1, naive_images=1) if tiny else {}
    for name, (test, bank) in workloads.items():
        out["results"][name] = {"rows": bench_rows(bank[:50], device), "cut": bench_cut(test, device, **cut_kw),
                                "match": bench_match(test, bank, device, naive_pairs=(1, 1) if tiny else (2, 3))}
    return out


def _summary(res: dict) -> str:
    lines = [f"threads={res['threads']} load average at start={res['load_average_at_start']}"]
    for name, r in res["results"].items():
        m, c, w = r["match"], r["cut"], r["rows"]
        lines.append(
            f"[{name}] match {res['workload'].split(',')[0]}: {m['fast_prepared_bank_s'] * 1e3:.1f} ms wall, "
            f"{(m['fast_prepared_bank_cpu_s'] or float('nan')) * 1e3:.1f} ms CPU "
            f"(with bank prep {m['fast_including_bank_preparation_s'] * 1e3:.1f} ms, dense "
            f"{m['dense_s']:.2f} s, naive ~{m['naive_extrapolated_s']:.0f} s extrapolated); "
            f"x{m['speedup_fast_vs_cpp']:.1f} vs C++ 1.79 s; exact={m['exact_fast_equals_dense']}")
        lines.append(f"[{name}] cut per image (median of {c['per_image_images']}): h {c['fast_h_s'] * 1e3:.2f} ms, "
                     f"h+v {c['fast_hv_s'] * 1e3:.3f} ms (Python path {c['python_path']['hv_s'] * 1e3:.2f} ms; C++ "
                     f"3.7-4.2 ms: x{c['speedup_vs_cpp_hv'][0]:.1f}-{c['speedup_vs_cpp_hv'][1]:.1f}; naive h "
                     f"{c['naive_h_s']:.2f} s, h+v "
                     f"{c['naive_hv_s']:.2f} s); 40 views h+v {c['fast_hv_40_views_s'] * 1e3:.0f} ms wall, "
                     f"{c['fast_hv_40_views_cpu_s'] * 1e3:.0f} ms CPU "
                     f"(naive ~{c['naive_hv_40_views_extrapolated_s']:.0f} s extrapolated); "
                     f"exact={c['naive_equals_fast']}")
        per = w["per_pair_s"]
        lines.append(f"[{name}] row distance per pair: runs {per['runs_all_pairs'] * 1e9:.0f} ns, dense "
                     f"{per['dense_pairs'] * 1e6:.2f} us, naive {per['naive'] * 1e6:.0f} us")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (bishtorch.threads.set_cpu_threads)")
    p.add_argument("--tiny", action="store_true", help="small sizes, one repeat (a smoke run)")
    args = p.parse_args(argv)
    if args.threads:
        set_cpu_threads(args.threads)
    res = run(args.device, args.tiny)
    path = write_result("bish_matching", res, device=args.device)
    print(_summary(res))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: the MuJoCo physics check of one grasp (:func:`bishtorch.grasp.physics.simulate_grasp`), target <= 1 s.

Run with ``python -m bishtorch.benchmarks.bm_physics`` (writes ``experiments/benchmarks/physics.json``). Cases, each the
whole check (MJCF text, compile, settle + close + lift 10 cm + hold = 850 steps of 2 ms):

- ``cylinder``: a primitive cylinder grasped across its middle (the test scene, :mod:`tests.grasp.test_physics`);
- ``cylinder_air``: the same hand 15 cm beside it (fingers close on air);
- ``cup_mesh``: procedural cup 0 as convex hulls of its parts' components (:func:`pieces_from_mesh`, timed apart as
  ``cup_pieces``), grasped across the body.

MuJoCo runs on the CPU (one thread); the machine is shared, so the load average is recorded.
"""

import os

import numpy as np

from bishtorch.benchmarks.common import cpu_only_args, time_fn, write_result
from bishtorch.data.procedural import make_object
from bishtorch.grasp.physics import pieces_from_mesh, side_grasp, simulate_grasp
from bishtorch.testing.scenes.physics import CENTER, CYLINDER


def _cup():
    mesh = make_object("cup", 0)
    V = mesh.vertices + np.array([0.9, 0.0, 0.0])
    body = V[np.unique(mesh.faces[mesh.face_labels == 0])]
    center = (0.5 * (body[:, 0].min() + body[:, 0].max()), 0.0, 0.5 * body[:, 2].max())
    return V, mesh.faces, mesh.face_labels, side_grasp(center)


def run(repeats: int = 5) -> dict:
    V, F, L, cup_grasp = _cup()
    cup = pieces_from_mesh(V, F, L)
    cases = {"cylinder": ([CYLINDER], side_grasp(CENTER)), "cylinder_air": ([CYLINDER], side_grasp((0.9, 0.15, 0.06))),
             "cup_mesh": (cup, cup_grasp)}
    res: dict = {"target_s": 1.0, "load_average": list(os.getloadavg()), "cases": {}}
    for name, (pieces, grasp) in cases.items():
        out = simulate_grasp(pieces, grasp, part=0)
        t = time_fn(lambda p=pieces, g=grasp: simulate_grasp(p, g, part=0), repeats=repeats)
        res["cases"][name] = {"median_s": t["median_s"], "iqr_s": t["iqr_s"], "n": t["n"], "cause": out.cause,
                              "steps": out.steps, "phases_s": out.seconds,
                              "steps_per_s": out.steps / max(out.seconds.get("simulate", 0.0), 1e-9)}
    t = time_fn(lambda: pieces_from_mesh(V, F, L), repeats=repeats)
    res["cases"]["cup_pieces"] = {"median_s": t["median_s"], "iqr_s": t["iqr_s"], "n": t["n"], "pieces": len(cup)}
    return res


def main(argv=None):
    a = cpu_only_args(argv, __doc__, "MuJoCo runs on the CPU", repeats=5)
    payload = run(a.repeats)
    path = write_result("physics", payload)
    for k, v in payload["cases"].items():
        extra = f" ({v['cause']}, {v['steps_per_s']:.0f} steps/s)" if "cause" in v else ""
        print(f"{k}: {v['median_s'] * 1e3:.0f} ms median (IQR {v['iqr_s'] * 1e3:.0f} ms){extra}")
    print(f"load average {payload['load_average']}; wrote {path}")


if __name__ == "__main__":
    main()

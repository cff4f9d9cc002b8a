"""The ``bishtorch`` console entry point: ``bishtorch <command> [args...]``.

Each command lives in its own module and is imported only when called, so ``bishtorch --help`` is fast.
Commands that run experiments take Hydra overrides (``key=value``); Hydra stays in ``bishtorch/cli``.
"""

import importlib
import os
import sys

COMMANDS = {
    "demo": ("bishtorch.cli.demo", "Procedural dataset -> render a held-out object -> pictures and PLY"),
    "segment-scene": ("bishtorch.cli.scene", "Scan recording (MCAP) -> fused map -> clusters -> parts"),
    "grasp": ("bishtorch.cli.grasp", "Scan recording (MCAP) -> segmented scene -> part-based grasp and motion"),
    "golden-check": ("bishtorch.testing.golden.cli", "Compare our kernels with the released C++ golden vectors"),
    "bench": ("bishtorch.cli.bench", "Run the benchmarks and write JSON results"),
    "train": ("baselines.pointnet.cli", "Train / evaluate the PointNet baselines on the shared folds"),
    "evaluate": ("bishtorch.cli.evaluate", "Cross-validated BiSH-PA experiments (Hydra; paper Tables II and III)"),
    "report": ("bishtorch.cli.report", "Collect experiment runs into the Markdown/HTML comparison report"),
    "rd-build": ("bishtorch.cli.rd_build", "Build the simulated RD-like dataset (scanned procedural objects)"),
    "trials": ("bishtorch.cli.trials", "The paper's part-based grasping trials (Fig. 11-12, Table IV)"),
}


def _usage() -> str:
    lines = ["usage: bishtorch [--debug] <command> [args...]", "", "commands:"]
    lines += [f"  {name:<14} {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "A bad input or setting: one line on stderr, exit code 2; --debug (or HYDRA_FULL_ERROR=1) shows "
              "the traceback."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--debug" in argv:
        argv.remove("--debug")
        saved = os.environ.get("BISHTORCH_DEBUG")
        os.environ["BISHTORCH_DEBUG"] = "1"
        try:
            return main(argv)
        finally:
            os.environ.pop("BISHTORCH_DEBUG") if saved is None else os.environ.update(BISHTORCH_DEBUG=saved)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"bishtorch: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    from bishtorch import memory, threads  # the CPU thread policy (bench threads): before torch starts OpenMP

    threads.prefer_passive_wait()
    from bishtorch.cli.common import debug, fail, is_input_error

    module = importlib.import_module(COMMANDS[name][0])
    threads.apply_thread_policy()
    memory.retain_freed_memory()                        # reuse freed temporaries (bishtorch.memory)
    try:
        return int(module.main(rest) or 0)
    except Exception as e:  # noqa: BLE001 - what a command let through: one line unless --debug
        if debug() or not is_input_error(e):
            raise
        return fail(f"bishtorch {name}", e)


if __name__ == "__main__":
    sys.exit(main())

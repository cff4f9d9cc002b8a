"""Training curves: loss and accuracy per epoch of one model (``curves.png`` beside its checkpoints) and of a
whole run (every fold and task in one figure, so that a reader sees where each plateaued)."""

import csv
import json
from pathlib import Path

from bishtorch.provenance import write_bytes
from bishtorch.viz import figure_png, pyplot

__all__ = ["plot_curves", "read_log", "plot_run_curves"]


def plot_curves(rows: list, path: Path, title: str = "") -> None:
    """Loss and accuracy per epoch (train and validation) to a PNG, written atomically."""
    plt = pyplot()

    ep = [r["epoch"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(ep, [r["train_loss"] for r in rows], label="train")
    ax[0].plot(ep, [r["val_loss"] for r in rows], label="val")
    ax[0].set(xlabel="epoch", ylabel="loss", title=title)
    ax[1].plot(ep, [r["train_acc"] for r in rows], label="train")
    ax[1].plot(ep, [r["val_acc"] for r in rows], label="val")
    ax[1].set(xlabel="epoch", ylabel="accuracy (%)")
    for a in ax:
        a.legend()
        a.grid(alpha=0.3)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.16, top=0.9, wspace=0.25)  # tight_layout costs ~1 s
    write_bytes(Path(path), figure_png(fig, dpi=80))


def read_log(path: str | Path) -> list[dict]:
    """A trainer's ``log.csv`` as rows of floats (``epoch`` as int)."""
    with open(path, newline="") as f:
        rows = [{k: float(v) if v not in ("", "nan") else float("nan") for k, v in r.items()}
                for r in csv.DictReader(f)]
    for r in rows:
        r["epoch"] = int(r["epoch"])
    return rows


def _best_epoch(rows: list[dict]) -> int:
    """The epoch the trainer selects: highest validation accuracy, then lowest validation loss, the earliest of
    equals; the last epoch without a validation split."""
    if all(r["val_acc"] != r["val_acc"] for r in rows):  # NaN: no validation split
        return rows[-1]["epoch"]
    return max(rows, key=lambda r: (r["val_acc"], -r["val_loss"], -r["epoch"]))["epoch"]


def plot_run_curves(run_dir: str | Path, title: str = "") -> bytes | None:
    """Every fold and task of a ``bishtorch train`` run in one figure (PNG bytes; ``None`` without logs).

    One row per task (classifier, segmenter), one column per fold of the first repetition: training loss
    (left axis) and validation accuracy (right axis) per epoch, the selected (best-validation) epoch marked; a
    run that stopped early ends where it stopped.
    """
    plt = pyplot()


    run_dir = Path(run_dir)
    rep = sorted(run_dir.glob("rep*"))
    folds = sorted(rep[0].glob("fold*"), key=lambda p: int(p.name[4:])) if rep else []
    if (run_dir / "run.json").is_file():  # every fold of the protocol, the ones not trained yet shown as such
        k = json.loads((run_dir / "run.json").read_text()).get("protocol", {}).get("folds", len(folds))
        folds = [run_dir / "rep00" / f"fold{i}" for i in range(max(k, len(folds)))]
    tasks = [t for t in ("cls", "seg") if any((f / t / "log.csv").is_file() for f in folds)]
    if not tasks:
        return None
    fig, axes = plt.subplots(len(tasks), len(folds), figsize=(3.1 * len(folds), 2.5 * len(tasks)), squeeze=False)
    names = {"cls": "classifier", "seg": "segmenter"}
    for i, task in enumerate(tasks):
        for j, fold in enumerate(folds):
            ax = axes[i][j]
            log = fold / task / "log.csv"
            if not log.is_file():
                ax.set_axis_off()
                ax.set_title(f"{names[task]}, fold {j}: not trained yet", fontsize=8)
                continue
            rows = read_log(log)
            ep = [r["epoch"] for r in rows]
            ax.plot(ep, [r["train_loss"] for r in rows], color="tab:blue", lw=1)
            ax.set_ylabel("train loss", color="tab:blue", fontsize=7)
            ax2 = ax.twinx()
            ax2.plot(ep, [r["val_acc"] for r in rows], color="tab:orange", lw=1)
            ax2.set_ylabel("val. accuracy (%)", color="tab:orange", fontsize=7)
            best = _best_epoch(rows)
            ax.axvline(best, color="0.4", ls="--", lw=0.8)
            ax.set_title(f"{names[task]}, fold {j}: best {best} of {ep[-1]}", fontsize=8)
            ax.set_xlabel("epoch", fontsize=7)
            for a in (ax, ax2):
                a.tick_params(labelsize=6)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return figure_png(fig)

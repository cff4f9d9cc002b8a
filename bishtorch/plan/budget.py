"""A planning budget's end on a clock (:class:`Deadline`).

Two clocks: ``"wall"`` (:func:`time.perf_counter`, what a robot waits) and ``"cpu"`` (:func:`time.process_time`,
the CPU time of this process: the same budget buys the same search whatever else the machine runs, so trials on a
shared machine are comparable across variants and runs; with one torch thread it is the planner's own time).
"""

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

__all__ = ["BudgetClock", "Deadline", "clock"]

BudgetClock = Literal["wall", "cpu"]
_CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}


def clock(kind: BudgetClock) -> Callable[[], float]:
    """The clock function of ``kind`` (``"wall"`` or ``"cpu"``)."""
    try:
        return _CLOCKS[kind]
    except KeyError:
        raise ValueError(f"budget clock must be 'wall' or 'cpu', not {kind!r}") from None


@dataclass(frozen=True)
class Deadline:
    """The end ``at`` of a budget on the clock ``kind``."""

    at: float
    kind: BudgetClock = "wall"

    @classmethod
    def after(cls, seconds: float | None, kind: BudgetClock = "wall") -> "Deadline | None":
        """``seconds`` from now on the clock ``kind`` (``None`` for no budget)."""
        return None if seconds is None else cls(clock(kind)() + seconds, kind)

    def left(self) -> float:
        """Seconds left on the clock (negative once passed)."""
        return self.at - clock(self.kind)()

    def passed(self) -> bool:
        return clock(self.kind)() >= self.at

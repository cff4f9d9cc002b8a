"""Shared result type of the golden checks (one module per golden set in this package)."""

from dataclasses import dataclass, field


@dataclass
class GoldenSetResult:
    """Outcome of checking one golden set.

    Attributes:
        name: set name (``rows``, ``slabs``, ``distances``, ``transfer``, ``pipeline``, ``excluded``).
        n_cases: number of cases checked.
        n_agree: number of cases whose outputs equal the released implementation's exactly
            (within the stated float tolerance for float maps).
        worst: human-readable description of the worst disagreement ("" when all agree).
        details: optional extra lines to print.
        counts_for_exit: False for sets without outputs to compare (``excluded``), which report
            handling only and never fail the check.
    """

    name: str
    n_cases: int
    n_agree: int
    worst: str = ""
    details: list[str] = field(default_factory=list)
    counts_for_exit: bool = True

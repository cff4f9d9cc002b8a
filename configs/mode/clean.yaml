# @package _global_
# The released code's quirks fixed (bish_spec.md section 11): scale-invariant render constants, clean slab
# cutting, +inf for degenerate DPs, exact nearest-foreground fill, uniform weights, smoothing to convergence.
render: {mode: clean}
bank: {mode: clean}
bish: {mode: clean}

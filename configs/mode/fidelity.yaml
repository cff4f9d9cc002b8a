# @package _global_
# The released implementation, quirks included (bish_spec.md sections 5-9).
render: {mode: fidelity}
bank: {mode: fidelity}
bish: {mode: fidelity}

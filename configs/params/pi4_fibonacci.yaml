# @package _global_
# Paper Table II, Pi4 with its 24 views on a Fibonacci sphere instead of a grid (an extra row, not the paper's).
defaults:
  - override /views: fibonacci24
params: {id: pi4_fibonacci, name: Pi4 Fibonacci}
render: {image_size: 256}
bank: {k_data: 5}
bish: {k_test: 10}

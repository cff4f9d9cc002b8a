# @package _global_
# Paper Table II, Pi5 with its 60 views on a Fibonacci sphere instead of a grid (an extra row, not the paper's).
defaults:
  - override /views: fibonacci60
params: {id: pi5_fibonacci, name: Pi5 Fibonacci}
render: {image_size: 256}
bank: {k_data: 5}
bish: {k_test: 10}

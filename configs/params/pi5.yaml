# @package _global_
# Paper Table II, Pi5: w_g 256, slabs 5/10, K_vv 60 (Fibonacci sphere).
defaults:
  - override /views: fibonacci60
params: {id: pi5, name: Pi5}
render: {image_size: 256}
bank: {k_data: 5}
bish: {k_test: 10}

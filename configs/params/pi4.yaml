# @package _global_
# Paper Table II, Pi4: w_g 256, slabs 5/10, K_vv 24 (the released code has only its 40-view grid: 24 views
# spread on a Fibonacci sphere).
defaults:
  - override /views: fibonacci24
params: {id: pi4, name: Pi4}
render: {image_size: 256}
bank: {k_data: 5}
bish: {k_test: 10}

# @package _global_
# Paper Table II, Pi4: w_g 256, slabs 5/10, K_vv 24, on a grid with the released 40-view grid's rule
# (views/grid24.yaml; the paper does not say how its views were placed). params=pi4_fibonacci: a Fibonacci sphere.
defaults:
  - override /views: grid24
params: {id: pi4, name: Pi4}
render: {image_size: 256}
bank: {k_data: 5}
bish: {k_test: 10}

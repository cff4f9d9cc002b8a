# @package _global_
# Paper Table II, Pi5: w_g 256, slabs 5/10, K_vv 60, on a grid with the released 40-view grid's rule
# (views/grid60.yaml; the paper does not say how its views were placed). params=pi5_fibonacci: a Fibonacci sphere.
defaults:
  - override /views: grid60
params: {id: pi5, name: Pi5}
render: {image_size: 256}
bank: {k_data: 5}
bish: {k_test: 10}

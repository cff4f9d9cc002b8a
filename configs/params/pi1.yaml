# @package _global_
# Paper Table II, Pi1 (the paper's choice for all later experiments): w_g 256, slabs 5/10, K_vv 40.
params: {id: pi1, name: Pi1}
render: {image_size: 256}
bank: {k_data: 5}
bish: {k_test: 10}

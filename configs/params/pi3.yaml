# @package _global_
# Paper Table II, Pi3: w_g 256, slabs 10/20, K_vv 40.
params: {id: pi3, name: Pi3}
render: {image_size: 256}
bank: {k_data: 10}
bish: {k_test: 20}

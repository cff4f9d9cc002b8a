# @package _global_
# Paper Table II, Pi2: w_g 512, slabs 5/10, K_vv 40.
params: {id: pi2, name: Pi2}
render: {image_size: 512}
bank: {k_data: 5}
bish: {k_test: 10}

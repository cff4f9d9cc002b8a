# Dataset (bank) images: K_d slabs, K_proto prototypes per category by seeded k-medoids.
k_data: 5
k_proto: 2
proto_seed: 0
mode: fidelity

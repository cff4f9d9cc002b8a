# BiSH-PA matching and fusion, as the released code does it.
k_test: 10               # K_t slabs per test image
mode: fidelity           # fidelity | clean (bish_spec.md section 11)
categorize: released     # released (test-to-prototype sum) | symmetric (paper eq. 3)
fusion: knn              # knn (released one-pass 50-NN smoothing) | graphcut (alpha-expansion, Potts)
graphcut_k: 10
graphcut_lambda: 0.5

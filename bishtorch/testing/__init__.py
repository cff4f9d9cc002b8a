"""Testing helpers, not a layer of the library: the golden-vector checker of our kernels against the released C++
(:mod:`bishtorch.testing.golden`, ``bishtorch golden-check``) and the scenes the tests and benchmarks share
(:mod:`bishtorch.testing.scenes`)."""

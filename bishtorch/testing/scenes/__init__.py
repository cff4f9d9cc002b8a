"""Small deterministic scenes shared by the tests and the benchmarks (so that a benchmark's inputs cannot drift from
the tested ones, and the benchmarks run from an installed package)."""

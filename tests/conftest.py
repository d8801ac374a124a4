import companion  # noqa: F401  (single-threaded BLAS before numpy/scipy load)

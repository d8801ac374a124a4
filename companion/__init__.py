"""Chat-PM companion: the flight-stack companion of a hybrid aerial/terrestrial manipulator."""

import os

# One thread per numerical library: the control loop's matrices are tiny, and a thread pool per
# call costs milliseconds on a loaded 2-core companion computer (measured: scipy 1.17's
# linalg.inv of a 6x6 took 8 ms with the default OpenMP pool, 12 us single-threaded).
# Must run before numpy/scipy load their BLAS and OpenMP runtimes.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

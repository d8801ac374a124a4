"""The internal simulator backend: plant, PX4 inner loops, sensors, lockstep engine."""

import companion  # noqa: F401  (sets single-threaded BLAS before numpy loads)

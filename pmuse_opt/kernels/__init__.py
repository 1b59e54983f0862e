"""Compiled (numba) kernels that are not yet beside what they serve.

Each kernel works on plain arrays (CSR/CSC index arrays, value arrays) with one dtype
signature (int64 indices, float64 values) and is compiled once per machine
(``numba.njit(cache=True)``).  The Python layers above compute the symbolic structure
once and call these for the values at every iteration.

The factorizations' kernels are in :mod:`pmuse_opt.linalg`, the model's in
:mod:`pmuse_opt.model_kernels`, the 30 Hz frame loop in :mod:`pmuse_opt.solvers.frame_kernels`.

* :mod:`.monitor` -- the monitor's per-sample neighbour searches on ~100 delay vectors.
"""

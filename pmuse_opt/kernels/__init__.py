"""Compiled (numba) kernels on fixed sparsity patterns: the inner loops of the model and the solvers.

Each kernel works on plain arrays (CSR/CSC index arrays, value arrays) with one dtype
signature (int64 indices, float64 values) and is compiled once per machine
(``numba.njit(cache=True)``).  The Python layers above compute the symbolic structure
once and call these for the values at every iteration.

* :mod:`.sparse` -- products on a fixed pattern: ``A^T diag(d) A`` into the upper
  triangle of a precomputed CSC pattern, symmetric matrix-vector products from it.
* :mod:`.ldl` -- the gain matrix of a network in 2x2 blocks (one per pair of buses) and
  its block ``L D L^T`` factorization.
* :mod:`.model` -- the quadratic model: triplet sorting, evaluation and Jacobian values.
* :mod:`.frames` -- whole warm-started solves of small (dense) frames in one call
  (:class:`pmuse_opt.solvers.FrameSolver`).
* :mod:`.monitor` -- the monitor's per-sample neighbour searches on ~100 delay vectors.
"""

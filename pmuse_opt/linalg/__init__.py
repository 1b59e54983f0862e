r"""The factorizations of the package: every solve, rank test, bound and hat matrix goes here.

One protocol, on the gain matrix ``G = A^T diag(d) A`` of a weighted Jacobian ``A``
whose sparsity pattern is fixed for a network and a meter layout:

1. **analyse a pattern** -- :meth:`NormalSolver.prepare` makes a plan once
   (:func:`make_plan`: :class:`BlockGainPlan`, the 2x2 blocks of the ``(Re V, Im V)``
   pairs with their AMD ordering and symbolic factor, or :class:`GainPlan`, the scalar
   upper pattern of ``A^T A``);
2. **refactor with new values and a diagonal shift** --
   :meth:`NormalSolver.factor_upper` ``(u, lam)`` factors ``G + lam I`` from the planned
   values ``u = plan.values(A.data, d)``; :class:`DampedSystem` wraps it as the damped
   least-squares step (K1), and Hachtel's augmented system (K2) for precise rows;
3. **solve** -- the factor's ``solve(rhs)``, residual-checked (a singular system raises
   :class:`SingularSystem`);
4. **inertia** -- :meth:`NormalSolver.positive_definite` (Sylvester: the signs of the
   pivots), the observability test;
5. **selected inverse** -- :func:`selected_inverse` (Takahashi's recurrence) and
   :func:`hat_diagonal` (the leverages), for bad data and the bounds.

Backends: dense (LAPACK Cholesky, :mod:`.dense`, :func:`use_dense`), the 2x2 block
``L D L^T`` (:mod:`.block_ldl`), QDLDL, and CHOLMOD where the optional ``cvxopt`` is
installed (:data:`CHOLMOD_MIN_N`).  The plan object (:class:`NormalSolver`) is held by
whoever reuses it (a :class:`~pmuse_opt.solvers.Problem`, a :class:`~pmuse_opt.Estimator`,
a :class:`~pmuse_opt.solvers.FrameSolver`), never cached behind the caller.  The other
modules: :mod:`.sparse` (products on a fixed pattern), :mod:`.chordal` (matrices on one
chordal pattern, the tracker's information form) and :mod:`.spectral` (rank and smallest
eigenpairs: the observability analysis).
"""

from .normal import (BACKENDS, CHOLMOD_MIN_N, DENSE_MAX_ENTRIES, DENSE_MAX_FLOPS, DENSE_MAX_N,
                     PRECISE_WEIGHT_RATIO, BlockGainPlan, DampedSystem, GainPlan, IndefiniteFactor,
                     NormalFactor,
                     NormalSolver, SingularSystem, cholmod_available, free_partners, gram,
                     make_plan, precise_rows, use_dense)
from .selinv import SelectedInverse, hat_diagonal, selected_inverse, structural_gram
from .spectral import ShiftedLDL, numerical_rank, smallest_eigenpairs, spd_inverse_diagonal

__all__ = ["BACKENDS", "CHOLMOD_MIN_N", "DENSE_MAX_ENTRIES", "DENSE_MAX_FLOPS", "DENSE_MAX_N",
           "PRECISE_WEIGHT_RATIO", "BlockGainPlan", "DampedSystem", "GainPlan", "IndefiniteFactor",
           "NormalFactor",
           "NormalSolver", "SingularSystem", "cholmod_available", "free_partners", "gram",
           "make_plan", "precise_rows", "use_dense",
           "SelectedInverse", "hat_diagonal", "selected_inverse", "structural_gram",
           "ShiftedLDL", "numerical_rank", "smallest_eigenpairs", "spd_inverse_diagonal"]

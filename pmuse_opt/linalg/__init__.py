r"""The factorizations of the package: every solve, rank test, bound and hat matrix goes here.

One protocol on the gain ``G = A^T diag(d) A`` of a fixed Jacobian pattern -- analyse the
pattern, refactor ``G + lam I`` with new values, solve (residual-checked), inertia,
selected inverse -- described with its backends in docs/factorization.md ("Where the
factorizations live").  Entry points: :class:`NormalSolver` (:meth:`~NormalSolver.prepare`,
:meth:`~NormalSolver.factor_upper`, :meth:`~NormalSolver.positive_definite`; held by whoever
reuses it, never cached behind the caller), :class:`DampedSystem` (the steps K1 and K2),
:func:`selected_inverse` and :func:`hat_diagonal`.  Modules: :mod:`.normal`, :mod:`.dense`,
:mod:`.block_ldl`, :mod:`.sparse` (products on a fixed pattern), :mod:`.selinv`,
:mod:`.chordal` (the tracker's information form), :mod:`.spectral` (rank and smallest
eigenpairs: observability).
"""

from .normal import (BACKENDS, CHOLMOD_MIN_N, DENSE_MAX_ENTRIES, DENSE_MAX_FLOPS, DENSE_MAX_N,
                     PRECISE_WEIGHT_RATIO, BlockGainPlan, DampedSystem, GainPlan, IndefiniteFactor,
                     NormalFactor, NormalSolver, SingularSystem, cholmod_available,
                     free_partners, gram, make_plan, precise_rows, use_dense)
from .selinv import SelectedInverse, hat_diagonal, selected_inverse, structural_gram
from .spectral import ShiftedLDL, numerical_rank, smallest_eigenpairs, spd_inverse_diagonal

__all__ = ["BACKENDS", "CHOLMOD_MIN_N", "DENSE_MAX_ENTRIES", "DENSE_MAX_FLOPS", "DENSE_MAX_N",
           "PRECISE_WEIGHT_RATIO", "BlockGainPlan", "DampedSystem", "GainPlan", "IndefiniteFactor",
           "NormalFactor", "NormalSolver", "SingularSystem", "cholmod_available",
           "free_partners", "gram", "make_plan", "precise_rows", "use_dense",
           "SelectedInverse", "hat_diagonal", "selected_inverse", "structural_gram",
           "ShiftedLDL", "numerical_rank", "smallest_eigenpairs", "spd_inverse_diagonal"]

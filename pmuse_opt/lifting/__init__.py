"""Polynomial-to-quadratic lifting (Sec. IV.E, eq. 9 of the paper) and real roots.

* :func:`lift` -- any polynomial system as quadratic forms ``z^T A_i z = c_i`` over
  ``z = (x, y, 1)`` (:class:`LiftedSystem`), solvable by every method of
  :func:`pmuse_opt.solve` with the homogenising 1 fixed;
* :func:`real_roots` -- deterministic multistart on the lifted system, each root polished
  by Newton on the original system and certified (:class:`RootsResult`);
* :mod:`.monomials` -- the choice of the monomial set ``S`` (exact minimal search or greedy).
"""

from .lift import LiftedSystem, lift, parse_system
from .monomials import MonomialSet, choose_monomials, is_admissible
from .roots import RootsResult, real_roots, root_box

__all__ = ["LiftedSystem", "lift", "parse_system", "MonomialSet", "choose_monomials",
           "is_admissible", "RootsResult", "real_roots", "root_box"]

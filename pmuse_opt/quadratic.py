r"""The sparse quadratic (Kronecker) measurement model of eqs. (2)–(4).

Every measurement is a quadratic form of the homogenised state ``z = (x; 1)``,

.. math::  h_i(z) = z^T M_i z, \qquad \tilde A\,(z \otimes z) = h,\qquad
           \tilde A = [\mathrm{vec}(M_1)^T; \dots; \mathrm{vec}(M_m)^T],

with ``x`` of length ``n`` and ``z`` of length ``n + 1`` (the last entry is the
homogenising 1).  A linear measurement ``l^T x + c`` is the form
``M = [[0, l/2], [l^T/2, c]]`` (eq. 4).

Storage and invariants
----------------------
The forms are stored once, as sparse triplets ``(row, a, b, value)`` of the entries of
the **symmetric** matrices ``M_i`` (both ``(a, b)`` and ``(b, a)`` are kept; duplicates
are summed), sorted by ``(row, a, b)`` when built by :meth:`QuadraticModel.from_triplets`
or :func:`~pmuse_opt.build.build_model`.  Symmetry is an invariant of the class: ``h``
does not depend on the antisymmetric part of ``M_i`` but the Jacobian formula of the
paper, ``A = 2 W \tilde A [I \otimes z][I_n; 0]``, is only right for symmetric ``M_i``.

Neither ``\tilde A`` nor ``z \otimes z`` is formed densely: ``h``, ``B(z)`` with
``B[i, a] = (M_i z)_a`` and the Jacobian ``2 B(z)[:, :n]`` (``evaluate``, ``bilinear``,
``jacobian``) are O(nnz) compiled kernels (:mod:`pmuse_opt.model_kernels`) on patterns built
at the first evaluation; ``\tilde A`` itself is sparse (``kron_matrix``, ``spectral_norm``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple, Sequence

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import ModelError
from .network import _is_number
import pmuse_opt.model_kernels as _km

__all__ = ["QuadraticModel"]

_DENSE_LIMIT = 4_000_000  # entries; dense_forms refuses models larger than this
_FREE_CACHE = 8  # patterns of J[:, free] kept per model (oldest dropped first)


def _readonly(a: np.ndarray) -> np.ndarray:
    """``a`` marked read-only (index arrays shared by the sparse matrices built from them)."""
    a.flags.writeable = False
    return a


def _index_dtype(maxval: int):
    """The index dtype scipy.sparse keeps for arrays with entries up to ``maxval``."""
    return np.int32 if maxval < np.iinfo(np.int32).max else np.int64


def _as_labels(labels):
    """A tuple, unless ``labels`` is already a read-only sequence (kept, not copied)."""
    if isinstance(labels, (list, np.ndarray)) or not isinstance(labels, Sequence):
        return tuple(labels)
    return labels


def _asarray(x, message: str) -> np.ndarray:
    """``np.asarray(x)``, or :class:`ModelError` with ``message`` if ``x`` is ragged."""
    try:
        return np.asarray(x)
    except Exception:  # noqa: BLE001 - numpy raises assorted types on ragged input
        raise ModelError(message) from None


def _real_array(x, name: str) -> np.ndarray:
    """``x`` as a float64 array; complex (whose imaginary part numpy would drop with a mere
    warning), bool, string and object arrays are refused (:class:`ModelError`)."""
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    arr = _asarray(x, f"`{name}` must be an array of real numbers; got {type(x).__name__} "
                      "that is not a regular array")
    if arr.dtype.kind == "c":
        raise ModelError(f"`{name}` must be real; got a complex array")
    if arr.dtype.kind not in "iuf":
        raise ModelError(f"`{name}` must be an array of real numbers; got dtype {arr.dtype}")
    return arr.astype(np.float64)


def _int_array(x, name: str) -> np.ndarray:
    """``x`` as a flat int64 array of indices (integral floats accepted); bool, string,
    object, non-integral, non-finite or beyond-int64 entries are refused."""
    arr = _asarray(x, f"`{name}` must be an array of integer indices; got {type(x).__name__} "
                      "that is not a regular array")
    k = arr.dtype.kind
    if k == "u" and arr.size and int(arr.max()) > np.iinfo(np.int64).max:
        raise ModelError(f"`{name}` holds an index beyond int64: {int(arr.max())}")
    if k == "f":
        bad = ~np.isfinite(arr) | (arr != np.round(arr)) | (np.abs(arr) >= 2.0 ** 63)
        if bad.any():
            raise ModelError(f"`{name}` must hold integer indices; got {arr.ravel()[bad.ravel()][0]}")
    elif k not in "iu":
        raise ModelError(f"`{name}` must be an array of integer indices; got dtype {arr.dtype}")
    return arr.astype(np.int64).ravel()


def _count(v, name: str) -> int:
    """An integer size below 2**53 (an integral float accepted; bool, str, None refused)."""
    if not _is_number(v):
        raise ModelError(f"`{name}` must be a positive integer; got {v!r}")
    if isinstance(v, (float, np.floating)) and not (np.isfinite(v) and v == int(v)):
        raise ModelError(f"`{name}` must be a positive integer; got {v!r}")
    if int(v) >= 2 ** 53:
        raise ModelError(f"`{name}` must be a positive integer below 2**53; got {v!r}")
    return int(v)


def _check_triplets(n, m, rows, a, b, values, names=("rows", "a", "b", "values")) -> None:
    """:class:`ModelError` for triplet arrays (int64, float64) of unequal lengths, or naming
    the first bad one: ``0 <= rows < m``, ``0 <= a, b <= n`` and finite values expected."""
    if not (rows.size == a.size == b.size == values.size):
        raise ModelError("triplet arrays must have equal lengths; got " + ", ".join(
            f"{k}={x.size}" for k, x in zip(names, (rows, a, b, values))))
    if rows.size and (rows.min() < 0 or rows.max() >= m):
        raise ModelError(f"triplet row index out of range 0..{m - 1}: "
                         f"found {int(rows.min())}..{int(rows.max())}")
    for name, idx in (("a", a), ("b", b)):
        if idx.size and (idx.min() < 0 or idx.max() > n):
            raise ModelError(f"triplet index `{name}` out of range 0..{n} "
                             f"(n unknowns plus the homogenising 1): found "
                             f"{int(idx.min())}..{int(idx.max())}")
    if not np.all(np.isfinite(values)):
        k = int(np.flatnonzero(~np.isfinite(values))[0])
        raise ModelError(f"triplet value {k} (row {int(rows[k])}) is not finite: {values[k]}")


def _strictly_sorted(rows, ia, ib) -> bool:
    """True if the triplets are strictly increasing in ``(row, a, b)`` (no duplicates)."""
    dr, da, db = (np.diff(np.asarray(x, dtype=np.int64)) for x in (rows, ia, ib))
    return bool(np.all((dr > 0) | ((dr == 0) & ((da > 0) | ((da == 0) & (db > 0))))))


def _symmetric(n, m, rows, ia, ib, vals) -> bool:
    """True if every entry ``(a, b)`` of a row has a twin ``(b, a)`` of the same value
    (triplets strictly sorted by ``(row, a, b)``, found by binary search of their keys
    ``(row (n+1) + a) (n+1) + b``, or ordered by ``(row, b, a)`` if a key would overflow)."""
    N1 = n + 1
    if m * N1 * N1 >= 2 ** 63:
        twin = np.lexsort((ia, ib, rows))
    else:
        key = (rows * N1 + ia) * N1 + ib
        twin = np.minimum(np.searchsorted(key, (rows * N1 + ib) * N1 + ia), max(key.size - 1, 0))
    return bool(np.array_equal(rows[twin], rows) and np.array_equal(ia[twin], ib)
                and np.array_equal(ib[twin], ia) and np.array_equal(vals[twin], vals))


class _Pattern(NamedTuple):
    """Fixed patterns of a model, built once (lazily) from its triplets: the arrays of
    :func:`~pmuse_opt.model_kernels.model_pattern` (the upper entries are every stored
    entry if the triplets lack the twin invariant; ``j_slots`` is ``None`` when every slot
    is a Jacobian slot), ``rows, ia, ib, vals`` the triplets sorted by ``(row, a, b)``, and
    ``(j_cols, j_indptr)`` in the index dtype scipy.sparse keeps (int32 when it fits), so
    wrapping copies of them costs no conversion (``j_cols64``, ``j_indptr64``: int64).
    """

    up_ptr: np.ndarray
    ua: np.ndarray
    ub: np.ndarray
    uc: np.ndarray
    rows: np.ndarray
    ia: np.ndarray
    ib: np.ndarray
    vals: np.ndarray
    slot_ptr: np.ndarray
    j_slots: np.ndarray | None
    j_cols: np.ndarray
    j_indptr: np.ndarray
    j_cols64: np.ndarray
    j_indptr64: np.ndarray


def _checked_pairs(pairs, n: int) -> np.ndarray:
    """``pairs`` as a read-only int64 array, or :class:`ModelError` naming the bad entry."""
    p = _asarray(pairs, "`pairs` must be an array of integers")
    if p.dtype.kind not in "iu" or p.shape != (n,):
        raise ModelError(f"`pairs` must hold one integer per unknown ({n}); got dtype "
                         f"{p.dtype}, shape {p.shape}")
    if p.dtype != np.int64 or p.flags.writeable:  # a copy: the caller's stays writeable
        p = p.astype(np.int64)
    bad = np.flatnonzero((p < -1) | (p >= n))
    if bad.size:
        raise ModelError(f"`pairs[{int(bad[0])}]` = {int(p[bad[0]])} is not -1 or an "
                         f"unknown 0..{n - 1}")
    k = np.flatnonzero(p >= 0)
    bad = k[(p[k] == k) | (p[p[k]] != k)]
    if bad.size:
        i = int(bad[0])
        raise ModelError(f"`pairs` must be symmetric without self-pairs: pairs[{i}] = "
                         f"{int(p[i])} but pairs[{int(p[i])}] = {int(p[p[i]])}")
    p.setflags(write=False)
    return p


#: what a :meth:`QuadraticModel.with_target` copy takes over: the fields but ``b``, and
#: the lazily built patterns (one ``_free_cache`` dict for the whole family)
_FAMILY = frozenset({"n", "m", "rows", "ia", "ib", "vals", "labels", "pairs",
                     "_layout_known", "_pattern", "_b_pattern", "_free_cache", "_slot_rows"})


@dataclass(frozen=True, eq=False)
class QuadraticModel:
    r"""Measurement functions ``h_i(z) = z^T M_i z`` over ``z = (x; 1)``.

    Build it with :meth:`from_triplets`; the constructor expects already symmetrised,
    deduplicated triplets.

    Attributes
    ----------
    n : int
        Number of unknowns (length of ``x``); ``z`` has ``n + 1`` entries.
    m : int
        Number of measurements (forms).
    rows, ia, ib : ndarray of int
        Triplet indices: entry ``M_rows[k][ia[k], ib[k]] = vals[k]``.
    vals : ndarray of float
        Triplet values (symmetric: the ``(b, a)`` twin of each off-diagonal entry is stored).
    labels : sequence of str, optional
        One human-readable label per row (e.g. ``"p_inj at bus 5"``), used in messages
        (a tuple, or a lazy read-only sequence such as ``MeasurementSet.label_view()``).
    b : ndarray of float, optional
        Target values of the forms (the measurements ``\tilde b`` of eq. 4, or the
        right-hand sides ``c_i`` of a lifted polynomial system); default zeros.
    pairs : ndarray of int, optional
        A partner of each unknown (``-1``: none), symmetric: the two coordinates ``Re V``
        and ``Im V`` of a bus (:func:`pmuse_opt.build_model` sets ``k <-> N + k``).  A
        hint for the solvers, which then plan and factorize the gain matrix in 2x2
        blocks (:mod:`pmuse_opt.linalg.block_ldl`).  It changes the elimination order, so
        results agree with the scalar path to rounding where the gain is regular; where it
        is singular (``reference=None`` without phasors) the stopping point can move
        within the flat directions.
    """

    n: int
    m: int
    rows: np.ndarray
    ia: np.ndarray
    ib: np.ndarray
    vals: np.ndarray
    labels: tuple = field(default=(), repr=False)
    b: np.ndarray | None = field(default=None, repr=False)
    pairs: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        for name, conv in (("rows", _int_array), ("ia", _int_array), ("ib", _int_array),
                           ("vals", _real_array)):
            if not isinstance(getattr(self, name), np.ndarray):  # a list: as an array
                object.__setattr__(self, name, conv(getattr(self, name), name).ravel())
        if len(self.labels) and len(self.labels) != self.m:
            raise ModelError(f"`labels` must have one entry per form ({self.m}); got "
                             f"{len(self.labels)}")
        if self.pairs is not None:
            object.__setattr__(self, "pairs", _checked_pairs(self.pairs, self.n))
        object.__setattr__(self, "b", self._checked_target(self.b))

    def with_target(self, b) -> "QuadraticModel":
        """The same forms with new target values ``b`` (shares the sparse pattern and the
        cached column restrictions of the Jacobian)."""
        self.__dict__.setdefault("_free_cache", {})  # shared by the family (_FAMILY)
        new = object.__new__(type(self))  # no __post_init__: forms and pairs were checked
        new.__dict__.update({k: v for k, v in self.__dict__.items() if k in _FAMILY})
        object.__setattr__(new, "b", new._checked_target(b))
        return new

    def _checked_target(self, b) -> np.ndarray:
        """``b`` (None: zeros) as a float array of one finite entry per form, else
        :class:`ModelError` naming the entry."""
        if b is None:
            return np.zeros(self.m)
        b = _real_array(b, "b")
        if b.shape != (self.m,):
            raise ModelError(f"`b` must have one entry per form ({self.m}); got {b.shape}")
        if not np.all(np.isfinite(b)):
            k = int(np.flatnonzero(~np.isfinite(b))[0])
            raise ModelError(f"`b` must be finite; entry {k} ({self.label(k)}) is {b[k]}")
        return b

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_triplets(cls, n: int, m: int, rows, a, b, values, *,
                      labels: Sequence[str] = (), target=None,
                      pairs=None) -> "QuadraticModel":
        """Build a model from possibly non-symmetric, duplicated triplets.

        Each triplet adds ``value * z_a * z_b`` to ``h_row``.  The forms are symmetrised
        (``M <- (M + M^T) / 2``) and duplicates summed, so the result does not depend
        on how a product was written (``z_a z_b`` or ``z_b z_a``).

        Parameters
        ----------
        n : int
            Number of unknowns; indices run over ``0..n`` where ``n`` is the homogenising 1.
        m : int
            Number of forms.
        rows, a, b : array_like of int
        values : array_like of float
        labels : sequence of str, optional
        target : array_like, optional
            Target values ``b`` of the forms (default zeros).
        pairs : array_like of int, optional
            See the class attribute (checked here, before any work).
        """
        n, m = _count(n, "n"), _count(m, "m")
        if n < 1 or m < 1:
            raise ModelError(f"`n` and `m` must be positive; got n={n}, m={m}")
        rows, a, b = _int_array(rows, "rows"), _int_array(a, "a"), _int_array(b, "b")
        values = _real_array(values, "values").ravel()
        _check_triplets(n, m, rows, a, b, values)
        if isinstance(labels, str) or not hasattr(labels, "__len__"):
            raise ModelError(f"`labels` must be a sequence of strings; got {labels!r}")
        if len(labels) and len(labels) != m:
            raise ModelError(f"`labels` must have one entry per form ({m}); got {len(labels)}")
        if target is not None:
            target = _real_array(target, "target")
        if pairs is not None:
            pairs = _checked_pairs(pairs, n)
        # each product summed on its unordered pair, then halved: summing the two mirrored
        # halves separately would let rounding make M slightly non-symmetric
        r, ia, ib, v = _km.symmetrise_triplets(n, m, rows, a, b, values)
        return cls._from_stored(n, m, r, ia, ib, v, labels=labels, target=target,
                                pairs=pairs)

    @classmethod
    def _from_stored(cls, n, m, rows, ia, ib, vals, *, labels=(), target=None, pairs=None):
        """A model from triplets already in stored form: symmetric (every off-diagonal
        entry with its twin of equal value), without duplicates or zeros, sorted by
        ``(row, a, b)``, int64/float64 (as :func:`~pmuse_opt.model_kernels.symmetrise_triplets`
        and :func:`~pmuse_opt.model_kernels.power_triplets` return them; not checked)."""
        model = cls(n=int(n), m=int(m), rows=rows, ia=ia, ib=ib, vals=vals,
                    labels=_as_labels(labels), b=target, pairs=pairs)
        model.__dict__["_layout_known"] = True  # the lazy patterns skip their checks
        return model

    @classmethod
    def from_dense(cls, forms, *, labels: Sequence[str] = (), target=None) -> "QuadraticModel":
        """Build a model from dense forms ``M_i`` of shape ``(m, n+1, n+1)`` (small models)."""
        forms = _real_array(forms, "forms")
        if forms.ndim != 3 or forms.shape[1] != forms.shape[2]:
            raise ModelError(f"`forms` must have shape (m, n+1, n+1); got {forms.shape}")
        r, a, b = np.nonzero(forms)
        return cls.from_triplets(forms.shape[1] - 1, forms.shape[0], r, a, b,
                                 forms[r, a, b], labels=labels, target=target)

    # ------------------------------------------------------------------ basics
    @property
    def nnz(self) -> int:
        """Number of stored nonzeros of ``\\tilde A`` (symmetric entries counted twice)."""
        return int(self.vals.size)

    def label(self, i: int) -> str:
        """Human-readable name of form ``i``."""
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) \
                or not -self.m <= i < self.m:
            raise ModelError(f"`i` must be a form index in 0..{self.m - 1}; got {i!r}")
        return self.labels[i] if self.labels else f"form {i}"

    def _check_z(self, z) -> np.ndarray:
        z = _real_array(z, "z")
        if z.shape != (self.n + 1,):
            if z.shape == (self.n,):
                raise ModelError(f"`z` must be the homogenised state (x; 1) of length "
                                 f"{self.n + 1}; got length {self.n} (append the 1)")
            raise ModelError(f"`z` must have shape ({self.n + 1},); got {z.shape}")
        return z

    def homogenise(self, x) -> np.ndarray:
        """Return ``z = (x; 1)``."""
        x = _real_array(x, "x")
        if x.shape != (self.n,):
            raise ModelError(f"`x` must have shape ({self.n},); got {x.shape}")
        return np.append(x, 1.0)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, z) -> np.ndarray:
        r"""``h = \tilde A (z \otimes z)``, i.e. ``h_i = z^T M_i z``, in O(nnz).

        Per row, over the stored entries with ``a <= b`` (sorted by ``(a, b)``):
        ``h_i = sum c_ab z_a z_b`` with ``c_aa = M_aa`` and ``c_ab = M_ab + M_ba``.
        ``z`` may have any last entry: with ``z = (y; 0)`` this is the pure quadratic
        part ``\tilde A (y \otimes y)`` used by the curvilinear residual formula.
        """
        z = self._check_z(z)
        if not np.all(np.isfinite(z)):
            k = int(np.flatnonzero(~np.isfinite(z))[0])
            raise ModelError(f"`z` must be finite; entry {k} is {z[k]}")
        L = self._pattern
        return _km.evaluate(L.up_ptr, L.ua, L.ub, L.uc, z)

    @property
    def forms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        r"""The stored forms ``(ptr, a, b, c)`` of ``h`` as the compiled kernels take them
        (:func:`~pmuse_opt.model_kernels.evaluate`): ``h_r(z) = sum_q c_q z_{a_q} z_{b_q}``
        over ``q`` in ``ptr[r]:ptr[r + 1]`` (a symmetric pair once); not to be written."""
        L = self._pattern
        return L.up_ptr, L.ua, L.ub, L.uc

    def _evaluate_weighted(self, z, w, wb=None) -> np.ndarray:
        """``w * h(z)`` or ``wb - w * h(z)`` in one compiled pass, for the solvers (``z``,
        ``w`` and ``wb`` are not checked: callers did)."""
        L = self._pattern
        return _km.evaluate_weighted(L.up_ptr, L.ua, L.ub, L.uc, z, w, wb)

    def _directional_weighted(self, z, y, w):
        """``(w * (J(z) y), w * h(y))`` in one compiled pass over the forms, for the
        solvers (``J(z) y = 2 z^T M_i y``; ``z``, ``y``, ``w`` are not checked: callers did)."""
        L = self._pattern
        return _km.directional_weighted(L.up_ptr, L.ua, L.ub, L.uc, z, y, w)

    @cached_property
    def _pattern(self) -> _Pattern:
        """Fixed patterns of ``h`` and of the Jacobian (see :class:`_Pattern`)."""
        rows, ia, ib, vals = self.rows, self.ia, self.ib, self.vals
        known = self.__dict__.get("_layout_known", False)
        if not known:  # built by the constructor directly: the kernels do no bounds checks
            r64, a64, b64 = (np.asarray(x, dtype=np.int64) for x in (rows, ia, ib))
            _check_triplets(self.n, self.m, r64, a64, b64, np.asarray(vals, dtype=np.float64),
                            ("rows", "ia", "ib", "vals"))
        if not known and not _strictly_sorted(rows, ia, ib):
            order = np.lexsort((ib, ia, rows))
            rows, ia, ib, vals = rows[order], ia[order], ib[order], vals[order]
        rows, ia, ib = (_km.as_int64(x) for x in (rows, ia, ib))
        vals = _km.as_float64(vals)
        up_ptr, ua, ub, uc, slot_ptr, j_slots, j_cols, j_indptr = _km.model_pattern(
            self.n, self.m, rows, ia, ib, vals)
        if not (known or (_strictly_sorted(rows, ia, ib)
                          and _symmetric(self.n, self.m, rows, ia, ib, vals))):
            # no twin invariant: h_i = sum over every stored entry of the row
            up_ptr = np.searchsorted(rows, np.arange(self.m + 1)).astype(np.int64)
            ua, ub, uc = ia, ib, vals
        idx = _index_dtype(max(slot_ptr.size, self.n + 2))
        return _Pattern(up_ptr=up_ptr, ua=ua, ub=ub, uc=uc, rows=rows, ia=ia, ib=ib,
                        vals=vals, slot_ptr=slot_ptr,
                        j_slots=None if j_cols.size == slot_ptr.size - 1 else j_slots,
                        j_cols=_readonly(j_cols.astype(idx)), j_indptr=_readonly(j_indptr.astype(idx)),
                        j_cols64=j_cols, j_indptr64=j_indptr)

    @cached_property
    def _b_pattern(self):
        """CSR ``(indptr, cols)`` of ``B(z)``, one entry per slot (:attr:`_slot_rows` in
        scipy's index dtype)."""
        idx = _index_dtype(max(self._pattern.slot_ptr.size, self.n + 2))
        return tuple(x.astype(idx) for x in self._slot_rows)

    def _jacobian_values(self, z, slots=None) -> np.ndarray:
        """``2 (M_i z)_a`` on the Jacobian slots (or on the given ``slots``)."""
        L = self._pattern
        if slots is None:
            slots = L.j_slots
        return _km.slot_values(L.slot_ptr, slots, L.ib, L.vals, z, 2.0)

    def _free_pattern(self, free: np.ndarray):
        """``(indptr, indices, slots, indptr64)`` of ``J[:, free]``, cached per ``free``
        (``indptr``, ``indices`` in scipy's index dtype, marked read-only)."""
        cache = self.__dict__.setdefault("_free_cache", {})
        key = (free.dtype.str, free.tobytes())
        hit = cache.get(key)
        if hit is None:
            L = self._pattern
            j_slots = np.zeros(0, dtype=np.int64) if L.j_slots is None else L.j_slots
            indptr, indices, slots = _km.restrict_columns(L.j_indptr64, j_slots, L.j_cols64,
                                                          free, self.n)
            idx = L.j_cols.dtype
            hit = (_readonly(indptr.astype(idx)), _readonly(indices.astype(idx)), slots, indptr)
            if len(cache) >= _FREE_CACHE:
                cache.pop(next(iter(cache)))
            cache[key] = hit
        return hit

    def bilinear(self, z) -> sp.csr_matrix:
        r"""The sparse ``m x (n+1)`` matrix ``B(z)`` with ``B[i, a] = (M_i z)_a``.

        ``B(z) z = h(z)``; ``h`` is linear in each argument of ``z_L^T M_i z_R`` with
        matrix ``B(z_R)`` (the ALS sub-problem); the Jacobian is ``2 B(z)[:, :n]``.
        The sparsity pattern does not depend on ``z`` (entries may be zero).
        """
        z = self._check_z(z)
        L = self._pattern
        indptr, cols = self._b_pattern
        data = _km.slot_values(L.slot_ptr, None, L.ib, L.vals, z)
        return sp.csr_matrix((data, cols.copy(), indptr.copy()), shape=(self.m, self.n + 1))

    def jacobian(self, z, free=None, *, dense: bool = False, row_scale=None):
        r"""``dh/dx = 2 \tilde A [I \otimes z][I_n; 0]``, ``m x n_free``.

        Entry ``(i, a)`` is ``2 (M_i z)_a = 2 sum_b M_i[a, b] z_b``, one compiled pass over
        the triplets of the slots ``(i, a)``, ``a < n``, of the model.  The sparse result
        has a fixed pattern (entries may be zero): the same for every ``z``.

        Parameters
        ----------
        z : ndarray, shape (n+1,)
        free : array of int, optional
            Columns (unknowns) to keep, in the given order; default all ``n``.  The
            pattern of ``J[:, free]`` is computed once per distinct ``free`` and cached
            (a few per model).
        dense : bool
            Return a dense ndarray instead (small models, where scipy.sparse overhead dominates).
        row_scale : array_like, shape (m,), optional
            Multiply row ``i`` by ``row_scale[i]`` (``W J`` for the weights ``W``), in
            the same pass.
        """
        z = self._check_z(z)
        free = self._check_free(free)
        if not isinstance(dense, (bool, np.bool_)):
            raise ModelError(f"`dense` must be True or False; got {dense!r}")
        if row_scale is not None:
            row_scale = self.check_weights(row_scale, "row_scale", positive=False)
        if dense:
            L = self._pattern
            J = np.zeros((self.m, self.n))
            rows = np.repeat(np.arange(self.m), np.diff(L.j_indptr64))
            J[rows, L.j_cols64] = self._jacobian_values(z)
            if row_scale is not None:
                J *= row_scale[:, None]
            return J if free is None else J[:, free]
        data, indices, indptr = self._jacobian_parts(z, free, row_scale)
        return sp.csr_matrix((data, indices.copy(), indptr.copy()),
                             shape=(self.m, self.n if free is None else int(free.size)))

    def _check_free(self, free):
        if free is None:
            return None
        free = _asarray(free, "`free` must be a 1-D array of column indices")
        if free.ndim != 1 or free.dtype.kind not in "iu":
            raise ModelError(f"`free` must be a 1-D array of column indices; got "
                             f"{free.dtype} with shape {free.shape}")
        if free.size and (free.min() < 0 or free.max() >= self.n):
            raise ModelError(f"`free` indices must lie in 0..{self.n - 1}; got "
                             f"{int(free.min())}..{int(free.max())}")
        return free

    def _jacobian_parts(self, z, free, row_scale):
        """``(data, indices, indptr)`` of the CSR Jacobian (optionally row-scaled); the
        index arrays are the model's cached, read-only ones (no copy)."""
        L = self._pattern
        if free is None:
            slots, indices, indptr, indptr64 = L.j_slots, L.j_cols, L.j_indptr, L.j_indptr64
        else:
            indptr, indices, slots, indptr64 = self._free_pattern(free)
        if row_scale is None:
            data = self._jacobian_values(z, slots)
        else:
            data = _km.row_slot_values(L.slot_ptr, slots, indptr64, L.ib, L.vals, z, 2.0,
                                       row_scale)
        return data, indices, indptr

    @cached_property
    def _slot_rows(self):
        """``(srow_ptr, slot_col)``: the slots of row ``r`` are ``srow_ptr[r]:srow_ptr[r+1]``
        (slots are runs of equal ``(row, a)``, in order), ``slot_col[s]`` is the column
        ``a`` of slot ``s`` (int64): the CSR pattern of ``B(z)``."""
        L = self._pattern
        first = L.slot_ptr[:-1]
        srow = np.searchsorted(L.rows[first], np.arange(self.m + 1)).astype(np.int64)
        return srow, np.ascontiguousarray(L.ia[first], dtype=np.int64)

    def _residual_jacobian(self, z, free, w, wb):
        """``(eps, A)`` with ``eps = wb - w h(z)`` and ``A = W J(z)[:, free]``, in one
        compiled pass over the slots (:func:`~pmuse_opt.model_kernels.residual_jacobian`),
        for the solvers: ``free`` strictly increasing or None, ``z``, ``w``, ``wb`` not
        checked (callers did).  ``A`` is the matrix of :meth:`_jacobian_shared`, bit for
        bit; ``eps`` is summed as ``sum_a z_a (M_i z)_a`` and agrees with
        :meth:`_evaluate_weighted` to rounding."""
        L = self._pattern
        srow, slot_col = self._slot_rows
        jcol = np.zeros(self.n + 1, dtype=np.bool_)
        if free is None:
            indices, indptr = L.j_cols, L.j_indptr
            jcol[:self.n] = True
        else:
            indptr, indices, _, _ = self._free_pattern(free)
            jcol[free] = True
        eps, data = _km.residual_jacobian(srow, L.slot_ptr, slot_col, L.ib, L.vals, z, jcol,
                                          w, wb, indices.size)
        return eps, sp.csr_matrix((data, indices, indptr),
                                  shape=(self.m, self.n if free is None else int(free.size)))

    def _jacobian_shared(self, z, free=None, row_scale=None) -> sp.csr_matrix:
        """:meth:`jacobian` (sparse) whose ``indices``/``indptr`` are the model's cached,
        read-only arrays: for the solvers, whose plans then recognise the pattern without
        comparing it.  ``z``, ``free`` and ``row_scale`` are not checked (callers did)."""
        data, indices, indptr = self._jacobian_parts(z, free, row_scale)
        return sp.csr_matrix((data, indices, indptr),
                             shape=(self.m, self.n if free is None else int(free.size)))

    # ------------------------------------------------------------------ matrices
    def kron_matrix(self) -> sp.csr_matrix:
        r"""``\tilde A`` as scipy.sparse CSR of shape ``m x (n+1)^2`` (never dense): column
        ``a (n+1) + b`` multiplies ``z_a z_b``, the ordering of ``z \otimes z``."""
        N1 = self.n + 1
        return sp.csr_matrix((self.vals, (self.rows, self.ia * N1 + self.ib)),
                             shape=(self.m, N1 * N1))

    def dense_forms(self) -> np.ndarray:
        """The forms ``M_i`` as a dense array ``(m, n+1, n+1)``; refused for large models."""
        size = self.m * (self.n + 1) ** 2
        if size > _DENSE_LIMIT:
            raise ModelError(f"dense_forms would allocate {size:,} entries "
                             f"(m={self.m}, n+1={self.n + 1}); the limit is {_DENSE_LIMIT:,}. "
                             "Use kron_matrix() or bilinear() instead.")
        out = np.zeros((self.m, self.n + 1, self.n + 1))
        np.add.at(out, (self.rows, self.ia, self.ib), self.vals)
        return out

    def _compressed(self, weights=None) -> sp.csr_matrix:
        """``W \\tilde A`` restricted to its nonzero columns (same singular values)."""
        key = self.ia * (self.n + 1) + self.ib
        uniq, col = np.unique(key, return_inverse=True)
        w = self.check_weights(weights)
        return sp.csr_matrix((self.vals * w[self.rows], (self.rows, col)),
                             shape=(self.m, uniq.size))

    def check_weights(self, weights, name: str = "weights", *,
                      positive: bool = True) -> np.ndarray:
        """``weights`` as a validated float array of shape ``(m,)`` (default ones).

        Raises :class:`ModelError` naming the first measurement whose weight is not
        positive and finite (``positive=False``: not finite).
        """
        if weights is None:
            return np.ones(self.m)
        w = _real_array(weights, name)
        if w.shape != (self.m,):
            raise ModelError(f"`{name}` must have one entry per measurement ({self.m}); "
                             f"got shape {w.shape}")
        bad = np.flatnonzero(~np.isfinite(w) | (w <= 0) if positive else ~np.isfinite(w))
        if bad.size:
            k = int(bad[0])
            raise ModelError(f"`{name}` must be {'positive and ' if positive else ''}finite; "
                             f"measurement {k} ({self.label(k)}) has value {w[k]}")
        return w

    def spectral_norm(self, weights=None) -> float:
        r"""``\mu = ||W \tilde A||_2``, the largest singular value, by sparse ``eigsh``.

        ``W = diag(weights)`` (default the identity).  Computed as the square root of
        the largest eigenvalue of the ``m x m`` sparse Gram matrix of the compressed
        ``W \tilde A`` (dense ``eigvalsh`` for tiny models).
        """
        C = self._compressed(weights)
        G = (C @ C.T).tocsr()
        if G.shape[0] <= 50:
            lam = float(np.linalg.eigvalsh(G.toarray())[-1])
        else:
            lam = float(spla.eigsh(G, k=1, which="LA", return_eigenvectors=False,
                                   tol=1e-10, maxiter=20 * G.shape[0])[0])
        return float(np.sqrt(max(lam, 0.0)))

    def subset(self, rows) -> "QuadraticModel":
        """The model of a subset of the forms, in the given order."""
        try:
            mask = np.asarray(rows)
        except Exception:  # noqa: BLE001 - ragged input
            mask = None
        if mask is not None and mask.dtype == bool:
            if mask.shape != (self.m,):
                raise ModelError(f"`rows` as a boolean mask must have shape ({self.m},); got "
                                 f"{mask.shape}")
            rows = np.flatnonzero(mask)
        else:
            if mask is not None and mask.ndim > 1:
                raise ModelError(f"`rows` must be 1-D; got shape {mask.shape}")
            rows = _int_array(rows, "rows")
        if rows.size == 0:
            raise ModelError("`rows` must select at least one form")
        if rows.min() < 0 or rows.max() >= self.m:
            raise ModelError(f"`rows` out of range 0..{self.m - 1}")
        known = self.__dict__.get("_layout_known", False)
        order = None if known else np.argsort(self.rows, kind="stable")  # known: sorted
        starts = np.searchsorted(self.rows if known else self.rows[order],
                                 np.arange(self.m + 1))
        counts = starts[rows + 1] - starts[rows]
        # the entries of the selected rows, row after row, in their stored order
        sel = (np.repeat(starts[rows] - np.cumsum(counts) + counts, counts)
               + np.arange(int(counts.sum())))
        if order is not None:
            sel = order[sel]
        new_rows = np.repeat(np.arange(rows.size), counts)
        # labels stay lazy (a large set's labels are needed only for a message)
        labels = _SubsetLabels(self.labels, rows) if len(self.labels) else ()
        sub = QuadraticModel(n=self.n, m=int(rows.size), rows=new_rows, ia=self.ia[sel],
                             ib=self.ib[sel], vals=self.vals[sel], labels=labels,
                             b=self.b[rows], pairs=self.pairs)
        if known:  # still sorted by (row, a, b) and symmetric
            sub.__dict__["_layout_known"] = True
        return sub

    def __repr__(self) -> str:
        return f"QuadraticModel(n={self.n}, m={self.m}, nnz={self.nnz})"


class _SubsetLabels(Sequence):
    """The labels of the rows ``rows`` of a labelled model, read when indexed."""

    def __init__(self, labels, rows: np.ndarray):
        self._labels = labels
        self._rows = np.array(rows, dtype=np.int64)
        self._rows.setflags(write=False)

    def __len__(self) -> int:
        return int(self._rows.size)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self._labels[int(r)] for r in self._rows[i])
        n = len(self)
        if not isinstance(i, (int, np.integer)) or not -n <= i < n:
            raise IndexError(i)
        return self._labels[int(self._rows[int(i) % n])]

    def __eq__(self, other):
        if isinstance(other, Sequence) and not isinstance(other, str):
            return len(self) == len(other) and all(a == b for a, b in zip(self, other))
        return NotImplemented

    __hash__ = None

    def __repr__(self) -> str:
        return f"labels of {len(self)} rows"

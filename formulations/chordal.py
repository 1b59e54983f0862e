r"""Chordal (clique) decomposition of the measurement graph, for the sparse Shor relaxation.

The Shor relaxation (:mod:`formulations.shor`) only reads the entries ``Z[a, b]`` that
some form ``M_i`` touches: the *aggregate sparsity pattern* ``E = {(a, b) : sum_i |M_i|_{ab}
!= 0}`` (the measurement graph on the ``n + 1`` coordinates of ``z = (x; 1)``).  If ``F``
is a chordal graph containing ``E`` with maximal cliques ``C_1 .. C_p``, then a partial
symmetric matrix specified on ``F`` has a positive semidefinite completion if and only if

.. math:: Z_{C_k C_k} \succeq 0 \qquad k = 1, \dots, p

(Grone, Johnson, Sá, Wolkowicz 1984), so one ``(n+1) x (n+1)`` cone can be replaced by
``p`` small cones on the clique blocks that share their overlapping entries, without
changing the optimum (Fukuda, Kojima, Murota, Nakata 2001; Molzahn, Holzer, Lesieutre,
DeMarco 2013 for power systems).

How the extension is built here:

1. the graph of the state coordinates (the homogenising coordinate ``n`` left out) is
   triangulated by a minimum-degree elimination ordering
   (:func:`networkx.algorithms.approximation.treewidth_min_degree`); its bags, reduced to
   the maximal ones, are the maximal cliques of the extension;
2. the homogenising coordinate is added to **every** clique (adding a universal vertex
   keeps a graph chordal).  That costs one row per block and makes every block carry
   its own copy of ``z z^T`` with ``z_n = 1``: on rank-one data block ``k`` is
   ``z_{C_k} z_{C_k}^T`` and ``z_{C_k} = Z_{C_k, n}`` is read off consistently;
3. a clique tree is the maximum-weight spanning tree of the clique intersection graph
   (weights ``|C_j \cap C_k|``; Gavril 1974 / Bernstein–Goodman);
4. optionally a child clique is merged into its parent when that lowers the cost
   estimate ``|C_p|^3 + |C_c|^3 > |C_p \cup C_c|^3`` (the clique-tree merge rule of
   Garstka, Cannon, Goulart 2020, *COSMO*): a child nested almost entirely in its parent
   costs an extra cone and many overlap couplings for little saving.

Nothing of size ``(n+1)^2`` is formed: the graph is a sparse adjacency and the cliques
are index arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
from networkx.algorithms.approximation import treewidth_min_degree, treewidth_min_fill_in

from pmuse_opt.quadratic import QuadraticModel

from .errors import FormulationError

__all__ = ["CliqueTree", "measurement_graph", "clique_tree"]

_ORDERINGS = {"min-degree": treewidth_min_degree, "min-fill": treewidth_min_fill_in}


@dataclass(frozen=True)
class CliqueTree:
    """Maximal cliques of a chordal extension of the measurement graph, and a clique tree.

    Attributes
    ----------
    n_nodes : int
        Number of coordinates of ``z`` (``n + 1``); node ``n_nodes - 1`` is the
        homogenising coordinate, which belongs to every clique.
    cliques : tuple of ndarray
        Sorted node indices of each clique.
    parent : ndarray of int
        Parent of each clique in the clique tree (``-1`` for the root).
    ordering : str
        Elimination heuristic used (``"min-degree"`` or ``"min-fill"``).
    merged : int
        Number of child cliques merged into their parents.
    """

    n_nodes: int
    cliques: tuple
    parent: np.ndarray
    ordering: str
    merged: int

    @property
    def sizes(self) -> np.ndarray:
        """Clique sizes."""
        return np.array([c.size for c in self.cliques], dtype=int)

    @property
    def n_cliques(self) -> int:
        """Number of cliques (PSD blocks)."""
        return len(self.cliques)

    def pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Pairs ``(a, b)``, ``a <= b``, of the chordal extension (diagonal included),
        sorted by ``a * n_nodes + b``: the entries of ``Z`` the sparse relaxation keeps."""
        keys = np.unique(np.concatenate([_pair_keys(c, self.n_nodes) for c in self.cliques]))
        return keys // self.n_nodes, keys % self.n_nodes

    def separators(self) -> tuple:
        """Overlap of each clique with its parent (empty for the root)."""
        return tuple(np.intersect1d(c, self.cliques[p]) if p >= 0 else np.empty(0, int)
                     for c, p in zip(self.cliques, self.parent))

    def check(self, model: QuadraticModel | None = None) -> None:
        """Raise :class:`FormulationError` unless the cliques are sorted node indices below
        ``n_nodes`` that hold the homogenising node ``n_nodes - 1`` each and cover every
        node and every measurement edge of ``model`` (``n_nodes == model.n + 1``), and the
        tree has the running-intersection property."""
        hub = self.n_nodes - 1
        if model is not None and self.n_nodes != model.n + 1:
            raise FormulationError(f"clique tree has {self.n_nodes} nodes; the model has "
                                   f"n + 1 = {model.n + 1}")
        parent = np.asarray(self.parent)
        if parent.shape != (len(self.cliques),) or not np.all((parent >= -1)
                                                              & (parent < len(self.cliques))):
            raise FormulationError(f"clique tree has {len(self.cliques)} cliques; `parent` "
                                   f"must hold one index in -1..{len(self.cliques) - 1} each; "
                                   f"got {parent.tolist()}")
        covered = np.zeros(self.n_nodes, bool)
        for k, c in enumerate(self.cliques):
            c = np.asarray(c)
            if c.ndim != 1 or c.size == 0 or c.min() < 0 or c.max() > hub \
                    or np.any(np.diff(c) <= 0):
                raise FormulationError(f"clique {k} must hold sorted distinct node indices "
                                       f"0..{hub}; got {c.tolist()}")
            if c[-1] != hub:
                # the rounding reads each block's z_C from its row of the homogenising node
                raise FormulationError(f"clique {k} lacks the homogenising node {hub}")
            covered[c] = True
        if not covered.all():
            raise FormulationError(f"clique tree misses node {int(np.flatnonzero(~covered)[0])}")
        if model is not None:
            keys = set(np.concatenate([_pair_keys(c, self.n_nodes) for c in self.cliques]).tolist())
            lo, hi = np.minimum(model.ia, model.ib), np.maximum(model.ia, model.ib)
            need = np.unique(lo * self.n_nodes + hi)
            missing = [k for k in need.tolist() if k not in keys]
            if missing:
                a, b = divmod(missing[0], self.n_nodes)
                raise FormulationError(f"clique tree misses measurement entry ({a}, {b})")
        # running intersection: the cliques holding a node form a connected subtree,
        # i.e. exactly one of them has a parent not holding the node.
        holders: dict[int, list[int]] = {}
        for k, c in enumerate(self.cliques):
            for v in c.tolist():
                holders.setdefault(v, []).append(k)
        sets = [set(c.tolist()) for c in self.cliques]
        for v, ks in holders.items():
            tops = sum(1 for k in ks if self.parent[k] < 0 or v not in sets[self.parent[k]])
            if tops != 1:
                raise FormulationError(f"clique tree violates running intersection at node {v}")


def _pair_keys(c: np.ndarray, n_nodes: int) -> np.ndarray:
    i, j = np.triu_indices(c.size)
    return c[i] * n_nodes + c[j]


def measurement_graph(model: QuadraticModel) -> sp.csr_matrix:
    r"""Adjacency of the aggregate sparsity pattern ``sum_i |M_i|`` (diagonal dropped).

    Returns a symmetric boolean ``(n+1) x (n+1)`` CSR matrix with an entry for every
    off-diagonal ``(a, b)`` that some form ``M_i`` touches.
    """
    if not isinstance(model, QuadraticModel):
        raise FormulationError(f"`model` must be a QuadraticModel; got {type(model).__name__}")
    n1 = model.n + 1
    off = model.ia != model.ib
    A = sp.csr_matrix((np.ones(int(off.sum()), bool), (model.ia[off], model.ib[off])),
                      shape=(n1, n1))
    A = ((A + A.T) > 0).tocsr()
    A.sum_duplicates()
    return A


def clique_tree(model: QuadraticModel, *, ordering: str = "min-degree",
                merge: bool = True) -> CliqueTree:
    """Chordal extension, maximal cliques and clique tree of ``model``'s measurement graph.

    Parameters
    ----------
    model : QuadraticModel
    ordering : {"min-degree", "min-fill"}
        Elimination heuristic of the triangulation (networkx).
    merge : bool
        Merge child cliques into parents by the rule of the module docstring.

    Returns
    -------
    CliqueTree
    """
    if ordering not in _ORDERINGS:
        raise FormulationError(f"`ordering` must be one of {sorted(_ORDERINGS)}; got {ordering!r}")
    A = measurement_graph(model)
    n1 = model.n + 1
    hub = n1 - 1
    G = nx.from_scipy_sparse_array(A[:hub, :hub])
    _, decomposition = _ORDERINGS[ordering](G)
    bags = sorted({frozenset(b) for b in decomposition.nodes}, key=len, reverse=True)
    # keep maximal bags only (a bag inside a larger one adds nothing)
    maximal: list[frozenset] = []
    member: dict[int, list[int]] = {}
    for bag in bags:
        cand = None
        for v in bag:
            ks = set(member.get(v, ()))
            cand = ks if cand is None else cand & ks
            if not cand:
                break
        if cand:
            continue
        k = len(maximal)
        maximal.append(bag)
        for v in bag:
            member.setdefault(v, []).append(k)
    cliques = [np.append(np.array(sorted(b), dtype=np.int64), hub) for b in maximal]
    if not cliques:                      # n = 1 ... only the hub's partner
        cliques = [np.arange(n1, dtype=np.int64)]
    parent = _spanning_tree(cliques, n1)
    merged = 0
    if merge:
        cliques, parent, merged = _merge(cliques, parent)
    tree = CliqueTree(n_nodes=n1, cliques=tuple(cliques), parent=parent, ordering=ordering,
                      merged=merged)
    return tree


def _spanning_tree(cliques: list, n1: int) -> np.ndarray:
    """Parent array of a maximum-weight spanning tree of the clique intersection graph."""
    p = len(cliques)
    if p == 1:
        return np.array([-1])
    rows = np.concatenate([np.full(c.size, k) for k, c in enumerate(cliques)])
    cols = np.concatenate(cliques)
    B = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(p, n1))
    W = (B @ B.T).tocoo()        # |C_j ∩ C_k| >= 1 for every pair (the hub): nonzero
    keep = W.row < W.col
    # maximum spanning tree = minimum spanning tree of (big - weight) (weights stay > 0)
    big = float(W.data.max()) + 1.0
    T = csgraph.minimum_spanning_tree(
        sp.csr_matrix((big - W.data[keep], (W.row[keep], W.col[keep])), shape=(p, p)))
    T = T + T.T
    order, pred = csgraph.breadth_first_order(T, 0, directed=False, return_predecessors=True)
    if order.size != p:
        raise FormulationError("clique intersection graph is disconnected")
    parent = np.where(pred < 0, -1, pred).astype(int)
    parent[0] = -1
    return parent


def _merge(cliques: list, parent: np.ndarray):
    """Merge children into parents while ``|C_p|^3 + |C_c|^3 > |C_p ∪ C_c|^3``."""
    sets = [set(c.tolist()) for c in cliques]
    parent = parent.copy()
    alive = np.ones(len(cliques), bool)
    children: dict[int, list[int]] = {}
    for k, q in enumerate(parent):
        if q >= 0:
            children.setdefault(int(q), []).append(k)
    # leaves first: process in reverse breadth-first order
    order = _bfs(parent)
    merged = 0
    for c in order[::-1]:
        q = int(parent[c])
        if q < 0:
            continue
        union = sets[q] | sets[c]
        if len(sets[q]) ** 3 + len(sets[c]) ** 3 > len(union) ** 3:
            sets[q] = union
            alive[c] = False
            for g in children.get(c, []):
                parent[g] = q
                children.setdefault(q, []).append(g)
            merged += 1
    keep = np.flatnonzero(alive)
    new_index = -np.ones(len(cliques), int)
    new_index[keep] = np.arange(keep.size)
    new_cliques = [np.array(sorted(sets[k]), dtype=np.int64) for k in keep]
    new_parent = np.array([new_index[parent[k]] if parent[k] >= 0 else -1 for k in keep])
    return new_cliques, new_parent, merged


def _bfs(parent: np.ndarray) -> np.ndarray:
    children: dict[int, list[int]] = {}
    roots = []
    for k, q in enumerate(parent):
        (children.setdefault(int(q), []) if q >= 0 else roots).append(k)
    out, queue = [], list(roots)
    while queue:
        k = queue.pop(0)
        out.append(k)
        queue.extend(children.get(k, []))
    return np.array(out, dtype=int)

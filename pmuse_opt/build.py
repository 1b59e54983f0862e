r"""From a network and measurements to the sparse quadratic model (eqs. 2–4).

With ``V = x + j y`` (``x = v_x``, ``y = v_y``) and a complex admittance row
``Y = G + j B`` the current is ``I_re = G x - B y``, ``I_im = B x + G y``, and

* power at bus/branch end ``k``:  ``P = x_k I_re + y_k I_im``, ``Q = y_k I_re - x_k I_im``;
* squared magnitudes:  ``|V_k|^2 = x_k^2 + y_k^2``,  ``|I|^2 = I_re^2 + I_im^2``;
* PMU phasors (linear, eq. 4):  ``x_k``, ``y_k``, ``I_re``, ``I_im`` as ``z^T M z`` with
  ``M = 1/2 [[0, l], [l^T, 0]]`` (the homogenising coordinate carries the linear part).

State indices: ``x_k -> k``, ``y_k -> N + k`` (``k`` = position in ``bus_ids``), the
homogenising 1 -> ``2N``.  Every kind is built from the CSR rows of ``Ybus``, ``Yf`` and
``Yt``, so the cost is O(nnz) in the number of buses: the stored (symmetrised) triplets
of each measurement are written directly by a compiled kernel
(:func:`pmuse_opt.model_kernels.power_triplets`).
"""

from __future__ import annotations

import numpy as np

from .errors import MeasurementError, ModelError
from .measurements import (BUS_KINDS, KINDS, MeasurementLabels, MeasurementSet,
                           measurement_values)
from .network import Network
from .model_kernels import power_triplets
from .quadratic import QuadraticModel

# measurement_values lives beside KINDS (pmuse_opt.measurements); re-exported here.
__all__ = ["build_model", "model_targets", "measurement_values", "state_to_voltage",
           "voltage_to_state", "start_state", "slack_frame"]


def voltage_to_state(V) -> np.ndarray:
    """``v = [Re V; Im V]`` of a 1-D array of (complex) voltages; non-finite entries
    propagate.  Anything else (strings, objects, ``None``, a 0-D or 2-D array) is refused
    with :class:`ModelError` naming ``V``."""
    V = _numeric_vector(V, "V", "an array of bus voltages", "iufc")
    return np.concatenate([V.real, V.imag]).astype(float)


def slack_frame(V, s: int) -> np.ndarray:
    """``V`` (complex bus voltages) rotated so that bus ``s`` (the slack) is real and
    non-negative: the frame the solvers use without PMU phasors (the Estimator's step 1
    of its reference).  A new array; ``V`` itself where ``V[s]`` is 0."""
    V = np.array(V, dtype=complex)
    if V[s] != 0:
        V *= np.exp(-1j * np.angle(V[s]))
        V[s] = abs(V[s])
    return V


def state_to_voltage(v) -> np.ndarray:
    """``V = v_x + j v_y`` from ``v = [v_x; v_y]`` (length 2N; or 2N + 1 whose last entry
    is the homogenising 1, which is dropped); non-finite entries propagate (a NaN last
    entry too: a failed solve's state).  A complex, non-numeric or not 1-D ``v``, or an odd
    length whose last entry is a number other than 1 (scale a homogenised ``z`` by
    ``1 / z[-1]`` first), is refused with :class:`ModelError` naming ``v``."""
    v = _numeric_vector(v, "v", "a real state [v_x; v_y]", "iuf").astype(float)
    if v.size % 2 == 1:
        if v[-1] != 1.0 and not np.isnan(v[-1]):  # NaN: a failed solve's, propagated
            raise ModelError(f"`v` has odd length {v.size}: a state [v_x; v_y] has even length "
                             f"2N, and 2N + 1 only with the homogenising 1 last; got last "
                             f"entry {float(v[-1])}")
        v = v[:-1]
    N = v.size // 2
    return v[:N] + 1j * v[N:]


def _numeric_vector(a, name: str, what: str, kinds: str) -> np.ndarray:
    """``a`` as a 1-D numeric array of dtype kind in ``kinds``, or ModelError naming it."""
    try:
        arr = np.asarray(a)
    except Exception:  # noqa: BLE001 - ragged input
        raise ModelError(f"`{name}` must be {what}; got {type(a).__name__}") from None
    if arr.dtype.kind not in kinds:
        raise ModelError(f"`{name}` must be {what}"
                         + ("" if "c" in kinds else " (real: pass voltage_to_state(V) for "
                            "complex voltages)")
                         + f"; got {type(a).__name__} of dtype {arr.dtype}")
    if arr.ndim != 1:
        raise ModelError(f"`{name}` must be {what}, one-dimensional; got shape {arr.shape}")
    return arr


def start_state(net, x0, error) -> np.ndarray:
    """The state ``[v_x; v_y]`` from a start ``x0``: ``"flat"`` (``net.flat_state()``), a real
    array of length 2N or N complex voltages, finite; else ``error`` (the caller's
    exception class) naming what arrived."""
    N = net.n_bus
    if isinstance(x0, str):
        if x0 != "flat":
            raise error(f"`x0` must be 'flat' or an array; got {x0!r}")
        return net.flat_state()
    try:
        x = np.asarray(x0)
    except Exception:  # noqa: BLE001 - ragged input
        raise error("`x0` must be 'flat' or an array of numbers") from None
    if x.dtype.kind not in "iufc":
        raise error(f"`x0` must be 'flat' or an array of numbers; got dtype {x.dtype}")
    if np.iscomplexobj(x):
        if x.shape != (N,):
            raise error(f"a complex `x0` must hold the N = {N} bus voltages; got shape "
                        f"{x.shape} (a real state [v_x; v_y] has length 2N = {2 * N})")
        x = np.concatenate([x.real, x.imag])
    x = x.astype(float)
    if x.shape != (2 * N,):
        raise error(f"`x0` must have length 2N = {2 * N} (or N = {N} complex); got shape "
                    f"{np.shape(x0)}")
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise error(f"`x0` must be finite; entry {int(bad[0])} is {x[bad[0]]}")
    return x


def _bus_lookup(net, buses):
    """Positions of external bus ids by binary search (-1 for an unknown id)."""
    ids = net.bus_ids
    order = np.argsort(ids, kind="stable")
    sorted_ids = ids[order]
    at = np.minimum(np.searchsorted(sorted_ids, buses), ids.size - 1)
    pos = order[at]
    return np.where(ids[pos] == buses, pos, -1)


def _kind_codes(kinds) -> np.ndarray:
    """Position in ``KINDS`` of each kind string (-1 for none of them): ASCII strings of up
    to 9 characters are packed 7 bits a character into one integer (injective: numpy pads
    with NUL), compared with each kind's integer instead of the strings."""
    kinds = np.ascontiguousarray(kinds)
    w = kinds.dtype.itemsize // 4
    code = np.full(kinds.size, -1, dtype=np.int64)
    if kinds.dtype.kind == "U" and 0 < w <= 9 and kinds.size:
        cp = kinds.reshape(-1).view(np.uint32).reshape(kinds.size, w)
        if int(cp.max()) < 128:
            packed = np.zeros(kinds.size, dtype=np.int64)
            for i in range(w):
                packed <<= 7
                packed |= cp[:, i]
            for c, k in enumerate(KINDS):
                if len(k) <= w:  # a longer kind cannot occur in this dtype
                    code[packed == sum(ord(ch) << 7 * (w - 1 - i) for i, ch in enumerate(k))] = c
            return code
    for c, kind in enumerate(KINDS):  # other string arrays: compare kind by kind
        code[kinds.reshape(-1) == kind] = c
    return code


def _coded(net, measurements):
    """Kind codes, positions (``pos``: bus position or branch row) and sides of the
    measurements, or None if one fails a test of :meth:`MeasurementSet.check_against`
    (known bus, branch row in range and in service), here vectorised."""
    code = _kind_codes(measurements.kind)
    if (code < 0).any():
        return None
    is_bus = code < len(BUS_KINDS)
    pos = measurements.branch.astype(np.int64, copy=True)
    if is_bus.any():
        bus_pos = _bus_lookup(net, measurements.bus[is_bus])
        if (bus_pos < 0).any():
            return None
        pos[is_bus] = bus_pos
    br = pos[~is_bus]
    if br.size and ((br < 0).any() or (br >= net.n_branch).any()
                    or not net.branch_in_service[br].all()):
        return None
    side = (measurements.side == "to").astype(np.int64)
    return code, pos, side


def model_for(net, measurements: MeasurementSet, model, error) -> QuadraticModel:
    """``model`` when it is ``build_model(net, measurements)`` (the same meters in the same
    order, a correlated pair with the same sigma ratio), built when None; else ``error``
    naming the first row that differs (the callers' own exception class)."""
    if model is None:
        return build_model(net, measurements)
    if not isinstance(model, QuadraticModel) or model.n != 2 * net.n_bus \
            or model.m != len(measurements):
        got = (f"n = {model.n}, m = {model.m}" if isinstance(model, QuadraticModel)
               else type(model).__name__)
        raise error(f"`model` must be build_model(net, measurements), a QuadraticModel "
                    f"with n = {2 * net.n_bus}, m = {len(measurements)}; got {got}")
    if isinstance(model.labels, MeasurementLabels):
        k = model.labels.first_difference(measurements)
        if k is not None:
            own, theirs = model.labels[k], measurements.describe(k)
            why = (f"its row {k} is {own}, the set's {theirs}" if own != theirs else
                   f"row {k} ({own}) is a correlated pair's second row with another sigma "
                   f"ratio to its first (the model's whitened row holds it)")
            raise error(f"`model` was built for other meters than `measurements`: "
                        f"{why}; pass build_model(net, measurements) or no model")
    return model


def build_model(net, measurements: MeasurementSet) -> QuadraticModel:
    """The :class:`QuadraticModel` of ``measurements`` on ``net``, rows in measurement order,
    over ``z = (v_x; v_y; 1)`` of length ``2N + 1`` (the form of each kind: module
    docstring), with the targets :func:`model_targets`.  Raises :class:`MeasurementError`
    for a measurement on an unknown bus or an unknown or out-of-service branch.
    """
    if not isinstance(net, Network):
        raise ModelError(f"`net` must be a Network (see load_case); got {type(net).__name__}")
    if not isinstance(measurements, MeasurementSet):
        raise MeasurementError(f"`measurements` must be a MeasurementSet; got "
                               f"{type(measurements).__name__} (use MeasurementSet.from_records)")
    N = net.n_bus
    pairs = np.concatenate([np.arange(N, 2 * N), np.arange(N)])  # Re V_k <-> Im V_k
    coded = _coded(net, measurements)
    out = None
    if coded is not None:
        code, pos, side = coded
        mats = (net.Ybus.tocsr(), net.Yf.tocsr(), net.Yt.tocsr())
        out = power_triplets(N, code, pos, side, *((Y.indptr, Y.indices, Y.data) for Y in mats),
                             net.branch_from, net.branch_to,
                             canonical=all(Y.has_canonical_format for Y in mats))
    if out is None:  # an invalid measurement (named by check_against) or a non-finite product
        measurements.check_against(net)
        for name, Y in (("Ybus", net.Ybus), ("Yf", net.Yf), ("Yt", net.Yt)):
            Y = Y.tocsr()
            bad = np.flatnonzero(~np.isfinite(Y.data))
            if bad.size:
                row = int(np.searchsorted(Y.indptr, bad[0], side="right")) - 1
                raise ModelError(f"an entry of `net.{name}` in row {row} is not finite "
                                 f"({Y.data[bad[0]]}): the measurements on such rows have no "
                                 f"finite model")
        raise ModelError("a triplet value of the model is not finite: a product of the "
                         "admittances overflows float64")
    model = QuadraticModel._from_stored(2 * N, len(measurements), *out,
                                        labels=measurements.label_view(),
                                        target=measurements.value, pairs=pairs)
    return _correlated_pairs(model, measurements) if measurements.has_pairs else model


def pair_whitening(ms: MeasurementSet):
    """``(i, p, k, c)`` of the correlated pairs of ``ms``: their second rows ``i``, first
    rows ``p``, ``k = rho s_i / s_p`` and ``c = sqrt(1 - rho^2)``; whitened, row ``i`` is
    ``(r_i - k r_p) / c`` (:func:`_correlated_pairs`)."""
    i = np.flatnonzero(ms.partner >= 0)
    p = ms.partner[i]
    return i, p, ms.rho[i] * ms.sigma[i] / ms.sigma[p], np.sqrt(1.0 - ms.rho[i] ** 2)


def _correlated_pairs(model: QuadraticModel, ms: MeasurementSet) -> QuadraticModel:
    r"""The rows of correlated pairs whitened (:attr:`MeasurementSet.rho`).

    For a pair ``(p, i)`` with covariance ``[[s_p^2, rho s_p s_i], [rho s_p s_i, s_i^2]]``
    the inverse Cholesky factor keeps row ``p`` (weight ``1/s_p``) and replaces row ``i`` by
    ``(r_i - k r_p) / l`` with ``k = rho s_i / s_p`` and ``l = s_i sqrt(1 - rho^2)``.  Row
    ``i`` of the model becomes ``(M_i - k M_p) / c``, its target ``(z_i - k z_p) / c``, with
    ``c = sqrt(1 - rho^2)``: weighted by ``1/s_i`` it is the whitened residual.
    """
    i, p, k, c = pair_whitening(ms)
    scale = np.ones(model.m)
    scale[i] = 1.0 / c
    coef = np.zeros(model.m)  # coefficient of the partner's row in row i
    coef[i] = -k / c
    src = np.full(model.m, -1, dtype=np.int64)
    src[p] = i  # row p's triplets are added to row i
    take = src[model.rows] >= 0
    rows = np.concatenate([model.rows, src[model.rows[take]]])
    a = np.concatenate([model.ia, model.ia[take]])
    b = np.concatenate([model.ib, model.ib[take]])
    v = np.concatenate([model.vals * scale[model.rows], model.vals[take]
                        * coef[src[model.rows[take]]]])
    return QuadraticModel.from_triplets(model.n, model.m, rows, a, b, v,
                                        labels=ms.label_view(), target=model_targets(ms),
                                        pairs=model.pairs)


def model_targets(ms: MeasurementSet, values=None) -> np.ndarray:
    r"""The targets ``b`` of ``build_model(net, ms)`` for the readings ``values`` (default
    ``ms.value``, in ``ms``'s order): the readings, a correlated pair's second row whitened
    to ``(z_i - k z_p) / c`` (:func:`_correlated_pairs`), so that ``(b - h(x)) / sigma`` is
    the whitened residual of every row.  ``values`` must hold one finite real number per
    row of ``ms`` (a pandas Series labelled with ``ms.labels()`` is read by its labels);
    else :class:`MeasurementError` naming it."""
    return _model_targets(ms, ms.value if values is None else _checked_readings(ms, values))


def _model_targets(ms: MeasurementSet, values) -> np.ndarray:
    """:func:`model_targets` of readings already checked (an :class:`~pmuse_opt.Estimator`
    validates each snapshot's values itself)."""
    z = np.array(values, dtype=float)
    i, p, k, c = pair_whitening(ms)
    if i.size:
        z[i] = (z[i] - k * z[p]) / c
    return z


def _checked_readings(ms: MeasurementSet, values) -> np.ndarray:
    """``values`` as an array of one finite real reading per row of ``ms``, else
    :class:`MeasurementError` naming the shape, dtype or entry."""
    try:
        a = np.asarray(ms.aligned(values, "values"))
    except MeasurementError:
        raise
    except Exception:  # noqa: BLE001 - ragged input
        raise MeasurementError(f"`values` must be an array of {len(ms)} readings; got "
                               f"{type(values).__name__}") from None
    if a.dtype.kind not in "iuf":
        raise MeasurementError(f"`values` must hold real numbers, one per measurement; got "
                               f"dtype {a.dtype}")
    if a.shape != (len(ms),):
        raise MeasurementError(f"`values` must have one entry per measurement ({len(ms)},); "
                               f"got shape {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        k = int(bad[0])
        raise MeasurementError(f"`values` must be finite; entry {k} ({ms.describe(k)}) is "
                               f"{a[k]}")
    return a

r"""Tracking (forecasting-aided) state estimation: an iterated extended Kalman filter whose
process noise lives where the physics is slow, in the bus injections.

State and transition
--------------------
The state is the Cartesian ``x = [v_re; v_im]`` (2N reals) with covariance ``P``.  The
transition is a random walk of the *power-flow specification* ``s(x)`` of every bus — the
quantities a power flow holds fixed: ``(P_i, Q_i)`` at a PQ bus, ``(P_i, |V_i|^2)`` at a PV
bus, ``|V_i|^2`` at the slack (2N - 1 rows) — with the slack's angle as the reference the
transition keeps (``space="injection"``, the default):

.. math::

    s_k = s_{k-1} + w_k, \quad w_k \sim N(0, \mathrm{diag}(d)\,dt), \qquad
    x_k - x_{k-1} \approx M w_k, \quad
    M = \begin{bmatrix} \partial s / \partial x \\ \partial \theta_{slack} / \partial x
        \end{bmatrix}^{-1}_{:, 1..2N-1},

so that ``P_pred = P + dt M diag(d) M^T`` (``M`` relinearized at every update that had
nonlinear rows, e.g. each SCADA scan, and every :data:`RELINEARIZE_EVERY` steps; with
``relinearize_settle`` at every step of a sudden change's settle window; with
``linearization_tol`` after every step whose linearization error is large, below).  Loads
drift, voltages follow through the power-flow equations: a change seen by a PMU moves the
buses without one, and a bus without injection keeps its zero injection as a constraint
(``hold_constant``).  The filter keeps the covariance in the coordinates ``y = T x``,
``T = [\partial s / \partial x; \partial \theta_{slack} / \partial x]`` (``M`` is the first
2N - 1 columns of ``T^{-1}``), where the prediction is diagonal,
``P_y <- P_y + dt diag(d, 0)``, and carries it into the new coordinates at each
relinearization, ``P_y <- (T' T^{-1}) P_y (T' T^{-1})^T``; ``P = T^{-1} P_y T^{-T}``.
``space="voltage"`` is the plain random walk of the coordinates, ``M = I`` (2N noise rows).
``transition="holt"`` adds Holt's trend: ``x_pred = x + b dt`` with
``b <- beta (x_k - x_{k-1}) / dt + (1 - beta) b`` after a step whose rows are all linear (a
PMU frame; a scan corrects, after seconds of drift, directions the PMUs do not see, and that
correction over one frame's ``dt`` made the trend recursion unstable: a gain of
``1 - beta T_scan / dt`` per scan, -5 on the paper's scenario); ``"random-walk"``:
``x_pred = x``.
``transition="trend"`` (dense form) is a local linear trend of the noise rows, the slope
``v`` a state of the filter with its own covariance:

.. math::

    s_k = s_{k-1} + v_{k-1}\,dt + w_k, \quad v_k = v_{k-1} + u_k, \quad
    u_k \sim N(0, \mathrm{diag}(d_v)\,dt),

so ``x_pred = x + M v dt`` and the covariance of ``(y, v)`` is predicted by
``F P F^T + dt diag(d, d_v)``, ``F = [[I, dt E], [0, I]]`` (``E`` puts the slopes on the
noise rows; the held rows' slopes are kept at zero).  A scan's Gauss–Newton runs on the
marginal of ``y``; the slopes follow by conditioning, ``v += P_vy P_yy^{-1} dy``.  The
slope noise ``d_v`` is identified on line by the same covariance matching of the slopes'
corrections against the propagated ``F P F^T`` (``slope_noise=None``, from
:data:`SLOPE_INIT`; floored at ``q_min``, scaled by the innovation level when ``d`` is
identified, not updated at a sudden change, 0 on the held rows).  The slopes' prior is
:data:`P0_SLOPE` and :data:`SLOPE_INIT` for every row, or, with ``slope_horizon`` ``tau``,
the one under which each row's unknown initial slope moves it over ``tau`` by as much as
its initial random walk ``d_0`` does, and the slope noise by as much again:

.. math::

    P_{v,0} \tau^2 = d_0 \tau, \quad d_{v,0} \tau^3 / 3 = d_0 \tau
    \quad\Longrightarrow\quad P_{v,0} = d_0 / \tau, \quad d_{v,0} = 3 d_0 / \tau^2

(``d_0`` = ``q_init`` when identified, else the given ``process_noise`` row).
The scenario's load scale drifts more smoothly than a random walk
(``benchmarks/tracking_consistency.py --oracle``): the trend carries that drift (not the
wind's mean reversion), at twice the dense state.

Update (iterated EKF as a WLS with the prior)
---------------------------------------------

.. math::

    x_k = \arg\min_x \sum_i \frac{(z_i - h_i(x) - c_i)^2}{s_i^2}
          + (x - x_{pred})^T P_{pred}^{-1} (x - x_{pred}),

solved by Gauss–Newton from ``x_pred`` with the posterior ``P = G^{-1}``,
``G = J^T S^{-1} J + P_pred^{-1}`` at the solution.  When every row present is linear (the
PMU phasors between scans) the minimiser is the Kalman update itself,
``K = P_pred J^T (J P_pred J^T + diag(s^2))^{-1}``, computed in that form (in ``y``, with
the Cholesky factor of the innovation covariance).  ``P`` is dense (2N x 2N): the tracker
refuses networks of more than :data:`DENSE_MAX_N` / 2 buses.

Aged measurements
-----------------
A value taken ``tau = t - taken_at`` seconds before the step is compared with the predicted
measurement at its own time stamp, ``c_i = -tau J_i b`` (Holt; 0 for the random walk), and
its variance grows with the process noise accumulated over ``tau`` through its Jacobian
row, ``s_i^2 = sigma_i^2 + tau J_i M diag(d) M^T J_i^T``.  ``transition="trend"``: the
value is of ``y - tau E v``, so the slopes enter its Jacobian (``-tau J_i M``, the Kalman
update of a PMU frame corrects them), ``c_i = -tau J_i M v`` and ``s_i^2`` also takes
``tau^3 / 3 J_i M diag(d_v) M^T J_i^T`` (``s_i^2`` and, for the innovations' tests, ``c_i``
at the prediction).  A scan (nonlinear rows present) runs its Gauss–Newton on the marginal
of ``y`` (the slopes by conditioning on it) when nothing is aged; when a value is aged it
runs on the joint ``(y, v)`` (:meth:`Tracker._iterate_joint`): the aged row's prediction
``h_i(x) - tau_i G_i(x) v`` with ``G = J(x) M`` at the iterate (``h(x - tau M v)`` to
first order in ``tau M v``) and Jacobian ``[J_i T^{-1}, -tau_i G_i]`` (the derivative of
``G`` along ``y`` dropped), the same ``s_i^2``.  Each aged row's noise is taken
independent of the other rows' and of the prior (``s_i^2`` is the diagonal only: the
noise over ``tau`` is shared by the rows, through ``G``, and is partly in ``P_pred`` when
``tau`` overlaps the step): one coordinate of a random walk (rate ``q``) measured once
with ``tau <= dt`` has the error variance ``P + 2 K (1 - K) q tau`` after the update,
``P`` the filter's (twice ``P`` for ``tau = dt``, an exact previous state and an exact
value, ``K = 1/2``).  An ``alarm`` inflates the prediction's noise only: the aged
variance keeps ``d`` and ``d_v``.

Innovations, bad data, process noise
------------------------------------
``nu_i = z_i - h_i(x_pred) - c_i`` with variance ``S_i = J_i P_pred J_i^T + s_i^2``; the
normalised innovation is ``nu_i / sqrt(S_i)``.  More than ``max_flagged`` PMU rows (source
``"pmu"``) with ``|nu_i| / sqrt(S_i)`` over ``threshold`` at once are a sudden change of the
state (the wind onset, a line trip): the step's process noise is raised where a step of
one noise row explains the innovations, by as much as they say,

.. math::

    P_{y,pred} \mathrel{+}= c\,\mathrm{diag}(w), \qquad
    w_j \propto \exp\big(\tfrac12 a_j^2 / b_j\big), \quad
    a_j = g_j^T S^{-1} \nu, \quad b_j = g_j^T S^{-1} g_j,

``w`` the profile-likelihood weights of "one step, in row ``j``" over the rows that can step
(``g_j`` the columns of ``J M``; the held rows cannot), ``c`` from covariance matching (the
mean of ``nu_i^2 / S_i`` over the PMU rows made 1), both computed without the PMU row
``i_0`` of the largest whitened residual.  A change the PMUs cannot place (two neighbouring
injections they see alike) thus keeps its uncertainty between the candidates instead of
being put where ``d`` happened to be larger.  If this leaves no other PMU row over the
threshold (their whitened residuals against the raised ``S`` computed without row ``i_0``
too: a gross error in ``i_0`` leaks into the others' through ``S^{-1}``, on case14 0.28 of
it into a neighbouring current's), row ``i_0`` is tested against the raised ``S``: a
whitened residual over :data:`SETTLE_FACTOR` times the threshold is bad data arriving with
the change (flagged and left out).  If it leaves one, the same is tried once without the
PMU row ``i_1`` of the best pair "a gross error ``epsilon`` in row ``i`` and a step
``delta`` of noise row ``j``" (when ``i_1 != i_0``): with a tight prior the change's own
whitened residual on a clean row can exceed the gross error's (case14, a 20 MW step with
the trend's prior: -26.8 against 18.9), and ``i_0`` is then that clean row.  The pair's
likelihood ratio is ``r_i^2`` plus the one-row ratio of the data without row ``i``,

.. math::

    \Lambda_{ij} = \frac{u_i^2 b_j - 2 u_i a_j h_{ij} + a_j^2 s_i}{s_i b_j - h_{ij}^2},
    \qquad u = S^{-1} \nu, \quad s_i = (S^{-1})_{ii}, \quad h_{ij} = (S^{-1} g_j)_i,

maximised over the PMU rows and the rows that can step.  Otherwise the change is not one
row's (a common move, a trip) and the noise is raised in the shape of ``d``,
``P_pred += f dt M diag(d) M^T`` with ``f`` from the same matching over all rows.  The
information form, which keeps ``S``'s diagonal only, computes the same weights from the
posterior of the unraised prior
(``S^{-1} nu = R^{-1} (z - h(x_post))``) for :data:`LOCATE_CANDIDATES` candidate rows
(``_locate_change``), on PMU frames, without the ``i_0`` test.  Otherwise (no sudden change) the PMU row with the largest
whitened residual ``r_i = (S^{-1} nu)_i / sqrt((S^{-1})_ii)`` (full ``S``; standard normal
for clean data, and larger than ``nu_i / sqrt(S_i)`` for a gross error in row ``i``) is
flagged and left out of the step when ``|r_i| > threshold`` — unless a step of one noise
row explains the innovations better (generalized likelihood ratios,
``max_j (g_j^T S^{-1} nu)^2 / (g_j^T S^{-1} g_j)`` over the columns ``g_j`` of ``J M``
against ``r_i^2``), or, within ``settle`` steps of a sudden change, ``|r_i|`` does not exceed
:data:`SETTLE_FACTOR` times the threshold: those are a sudden change too.  The first step
(no prediction yet) flags nothing.  When the layout has nonlinear rows, nothing below is
identified from the steps up to and including the first one with nonlinear rows (a scan)
or whose PMU rows alone observe the network (structural rank 2N): before it the state is
not determined, and its corrections are of the initial prior ``p0``, not of the process
noise (from them every row went to ``q_min``).
With ``process_noise=None`` the noise rows ``d`` are identified on line by covariance
matching of the state corrections (Myers & Tapley 1976) mapped to the noise rows:
with ``J_s = \partial s / \partial x`` (the identity in voltage space),

.. math::

    \hat d_i = \frac{[J_s (x_k - x_{pred})]_i^2 + [J_s (P_k - P_{k-1}) J_s^T]_{ii}}{dt},
    \qquad r_i \leftarrow (1 - a) r_i + a \hat d_i, \qquad d_i = \max(r_i, q_{min}),

(``E[(x_k - x_pred)(x_k - x_pred)^T] = P_pred - P_k`` for a consistent filter, so the
numerator estimates ``dt d_i``), from ``r_i = q_init`` on every row or, with
``noise_prior="load"`` (injection space), from a prior shaped by the loads,

.. math::

    r_{i,0} = q_{init} \, L_i^2 / \overline{L^2}, \qquad d_{i,0} = \max(r_{i,0}, q_{min}),

``L_i`` the case's load of row ``i`` (``PD`` or ``QD`` of its bus in p.u.; 0 for the
``|V|^2`` rows and the buses without load) and ``\overline{L^2}`` the mean of ``L_i^2`` over
the rows with a load.  A load is its nominal value times a relative demand,
``s_i = -L_i \lambda_i(t)``: relative fluctuations of one size move the rows in proportion to
``L_i``, their variances in proportion to ``L_i^2``.  This matters for the rows the PMUs do
not see: between scans nothing identifies them, and a scan (SCADA of sigma 0.01 p.u. against
a median drift of 3.5e-4 p.u. in 2 s on the paper's scenario; docs/tracking.md, "Consistency
per phase") resolves their rate only over tens of seconds, so they keep their prior (and, with ``slope_horizon``, the slopes' prior
tied to it) for most of a run.  Rows without a load (a generator's ``P``, a bus with only a
shunt) start at ``q_min``: their drift must be identified.  At a sudden change the rows
that moved take the change's level at once, ``r_i <- max(r_i, \hat d_i)``.  At a scan the
correction ``dy_i`` of a row the PMUs barely see carries the variance accumulated since
the previous scan, ``Delta_i = [P_pred - P_k]_ii`` (tens of frames' ``dt d_i``), and
``\hat d_i`` is one chi-square(1) sample of it minus its mean, divided by one frame's
``dt``: its median is ``-0.55 Delta_i / dt``, so at most scans the smoothed ``r_i`` of
those rows went negative and ``d_i`` sat at ``q_min`` (a third to a half of the load rows of
the paper's scenario in every phase after the first scan; 14-18 % with the rule below).
With ``scan_matching="scale"`` a step with nonlinear rows takes instead the estimate of the
scale of that variance, ``dy_i \sim N(0, c_i Delta_i)`` with ``Delta_i`` grown by ``d_i``:

.. math::

    \hat d_i = d_i \, \frac{dy_i^2}{\Delta_i}, \qquad
    \Delta_i = [P_{y,pred} - P_{y,k}]_{ii} > 0 \quad (\hat d_i = d_i \text{ otherwise}),

(positive, mean ``d_i`` for a consistent filter; the slopes' ``d_v`` alike), smoothed as
above; the PMU frames keep Myers–Tapley's rule.  The level of all rows is then pulled to what
the PMU innovations say (innovation-based covariance matching):
``gamma <- gamma exp(a_g (mean_i nu_i^2 / S_i - 1))`` over the clean PMU rows, and
``d = max(gamma r, q_min)`` (``innovation_rate`` ``a_g``; 0 switches it off).  With
``hold_constant`` (default) the rows the physics holds constant — ``P``, ``Q`` of the buses
without load, shunt or generator (:attr:`~pmuse_opt.network.Network.zero_injection_buses`,
except the ``injection_buses`` given: an injection the tables do not list)
and the ``|V|^2`` set points of the PV buses and the slack — keep
``d_i = 0`` (no drift: they are not identifiable from the data, their true drift being far
below what one scan resolves; ``q_min`` where the dense form's held-row projection does not
hold them, see below), or ``max(q_min, held_ratio max_j d_j)`` with ``held_ratio`` above 0.
With ``noise_split="prior"`` (dense form) a PMU frame (no sudden change) moves each row only
by the share of the frame's information about the row's own step ``w_i`` that the other rows'
steps leave to it, and pulls the rest of the row back to its prior level ``r_{i,0}`` (the
initial ``r_i``, ``noise_prior``'s):

.. math::

    r_i \leftarrow (1 - a) r_i + a \big(e_i \hat d_i + (1 - e_i) r_{i,0}\big), \qquad
    e_i = \frac{g_i^T S^{-1} g_i}{c_i / (1 + dt\,d_i c_i)}, \quad
    c_i = g_i^T S_0^{-1} g_i, \quad S_0 = S - dt\,G\,\mathrm{diag}(d)\,G^T,

``g_i`` the columns of ``G = J M`` (the PMU rows' Jacobian in the noise rows), ``S`` the
frame's innovation covariance and ``S_0`` the same without this step's process noise
(``dt`` times ``alarm_inflation`` at an alarm):
``g_i^T S^{-1} g_i`` is the information about ``w_i`` with every row's step unknown,
``c_i / (1 + dt d_i c_i)`` the same with only row ``i``'s (the others' known), so
``e_i`` in [0, 1] is 1 for a row the PMUs see apart from the others and about
``d_i / \sum_j d_j`` for one of rows they see along one direction (``e_i = 1`` for a row
the frame does not see: scans identify those).  Myers–Tapley's estimate of any split of such
a cluster's total is close to a fixed point (each row takes a share of every correction);
the rule keeps the total in the rows that carry it and returns the others to their prior
(the wind bus 4 and its neighbours 3, 5, 7, 8 of the paper's scenario; docs/tracking.md,
"Consistency per phase").  ``e`` is recomputed every :data:`SPLIT_EVERY` PMU frames (one
Cholesky factor of ``S_0`` and two products with ``G``) and reused between; scans and sudden
changes keep their rules.

The loads' common slope (``common_mode="load"``, the trend)
---------------------------------------------------------
Loads move together (a system load profile: every load of the paper's scenario scales by
one factor).  With diagonal slope noise a row the PMUs do not see cannot learn that the
rows they see are ramping: on case14 with PMUs at buses 2 and 9 and every load ramped 30 %
up and back over 5 s, the closest variant of docs/tracking.md (slope priors tuned to the
paper's slow drift) ended with ``P`` at bus 5 12.7 of its standard deviations off (its
true peak slope 70 times its slope prior's standard deviation) and NEES 328 (28 dof).
``common_mode="load"`` adds the loads' common slope to the slopes' noise,

.. math::

    u_k \sim N\big(0, (\mathrm{diag}(d_v) + q_s\,c\,c^T)\,dt\big), \qquad
    c_i = -L_i

(``L_i`` the case's ``PD`` or ``QD`` of row ``i``'s bus in p.u., 0 for the ``|V|^2`` and
held rows; ``q_s`` the variance rate of the relative demand's common slope), so a common
ramp seen at the PMU rows moves every load's slope in proportion to its load.  Each PMU
frame (no sudden change) tests the common move: ``g = J_y c`` (the frame's signature of
every load moving along ``c``) and

.. math::

    u = \frac{(g^T S^{-1} \nu)^2}{g^T S^{-1} g}, \qquad
    \log q_s \leftarrow \log q_s + a\,\big(\min(u, u_{cap}) - u_0\big), \qquad
    q_s \ge q_{floor}

(chi-square(1) for a consistent filter: ``(g^T S^{-1} g)(u - 1) / 2`` is the frame's
log-likelihood derivative along ``S + beta g g^T``; ``a`` = ``adapt_rate``, ``u_0`` =
:data:`COMMON_TARGET`, ``u_cap`` = :data:`COMMON_CAP`, ``q_floor`` = :data:`COMMON_FLOOR`,
also the start).  The target is above 1: with ``u_0`` = 1 (the likelihood's own fixed
point) ``q_s`` grew to 1e-4 to 6e-4 on the paper's scenario and the steady phase's NEES
fell below its band (the frames' innovations ask for the common slope, the error over the
2 s between scans does not: the load scale's cycle and AR(1) part are not a random-walk
slope); with ``q_s`` held at the floor the mean ``u`` over a run is 1.54-1.73 there (the
closest variant, seeds 0-7) and 8.8 on the case14 ramp, which the target separates (with
the ramp's exact values its last frame's NEES is 19.5 and 21 % of its frames are over
the 99.9 % quantile, against 328 and 97 % without the option; with the layout's noise on
the values (seeds 0-5) the share over the quantile fell on 2 seeds and stayed on 4; the
paper's scenario keeps the closest variant's numbers).  The
slopes' own rows are identified apart from the common part (``dt q_s c_i^2`` is taken off
their Myers–Tapley estimates), and an aged value's variance takes
``tau^3 / 3 q_s (J_i M c)^2``.

Held rows (``project_held``, dense form)
----------------------------------------
The update is linear in ``y = T x``, but ``s(x + dx) = s(x) + T dx + O(|dx|^2)``: at every
step a held row moves by the second-order term (``|V_b|^2`` grows by ``|dV_b|^2``), and
over a run that drift left the estimate's PV-bus ``|V|^2`` several of its standard
deviations from the truth while the filter believed it pinned (the NEES excess after the
wind event of the paper's scenario sat in those rows; ``tests/test_tracking.py`` has the
case14 check).  At each relinearization (at most every :data:`RELINEARIZE_EVERY` steps)
one Newton step along the held coordinates of ``y`` (the others fixed to first order)
restores the belief,

.. math::

    x \leftarrow x - T^{-1}_{:,H} \big(s_H(x) - b_H\big), \qquad
    b_H \leftarrow b_H + T_H (x_k - x_{k-1}) \text{ at every step},

``H`` the held rows, ``b_H`` the filter's belief of them (``s_H`` of the first estimate,
or, when the layout has nonlinear rows, of the first step's that determined the state, as
above: before it the estimate may be the flat start's; then moved by each step's linear
change): the estimate projected on the constraint the transition assumes (estimate
projection, Simon & Chia 2002).  Holt's trend learns from the estimate before the
projection.  The slack angle (also held) is not
projected: with it the dense form's error on case118 (``benchmarks/tracking.py --seeds 0``)
was 9.5e-3 instead of 1.1e-3.
A sudden change placed in one noise row moves the state far in one frame, and the other
rows then move by that step's second-order term while the filter believes them where its
prior holds them (case14, a 20 MW load step at bus 14 with PMUs at buses 2 and 9 and the
priors of ``benchmarks/tracking.py``'s closest variant: ``Q`` at bus 14 off by 0.0143 p.u.,
7.7 of its standard deviations, and a second change declared three frames later).  So
after an accepted one-row raise (:meth:`Tracker._raise_for_change`) the update of a PMU
frame is redone with the step's remainder at the linear update ``x_1`` taken off the
prior's mean, with the same gain,

.. math::

    \rho = s(x_1) - s(x_{pred}) - T_s (x_1 - x_{pred}), \qquad
    a = a_{pred} + K \nu - (I - K H) [\rho; 0]

(``a`` = ``y``, or ``(y, v)`` with the trend; exact ``rho``: ``s`` is quadratic): one
Gauss–Newton correction of the WLS whose prior is on the exact ``s(x) - s(x_pred)``, with
``T`` kept as its Jacobian.  A row the prior holds tightly takes the whole ``-rho_i``, a
row the frame measures keeps what the frame says; the covariance, the identification of
``d`` and the held rows' belief ``b_H`` keep the linear update's.
``T`` is fixed between relinearizations, but ``s`` is quadratic in the Cartesian
voltages, so the error of the linear coordinates is known exactly,

.. math::

    e = s(x) - s(x_l) - T_s (x - x_l) = s_2(x - x_l)

(``x_l`` the state of the last linearization, ``s_2`` the quadratic part of ``s``: the
constant and linear terms cancel).  During a fast change that no sudden-change
test catches (the wind's 0.3 s raised-cosine ramps of the paper's scenario: 0.07 p.u. a
frame at most, under the threshold) ``e`` grows with ``|x - x_l|^2`` and is an error in
the held coordinates the filter believes pinned: on one seed their NEES was 143 and 371
(17 dof) in the last two frames of the ramp-down, before the scan at 14 s relinearized
(docs/tracking.md, "Consistency per phase").  With
``linearization_tol`` (dense form, injection space) a step after which
``sum_i e_i^2 / P_{y,ii} > linearization_tol`` (the error in units of the filter's own
variances of ``y``) relinearizes ``T`` and projects the held rows as a scan does.
An alarm of the situational-awareness monitor (``step(..., alarm=True)``) multiplies the
process noise of that step by ``alarm_inflation``.

Information form (``form="information"``; the default beyond :data:`AUTO_DENSE_MAX_N`)
--------------------------------------------------------------------------------------
Nothing dense is formed.  One chordal pattern ``F`` (the Cholesky pattern of
``struct(J^T J + T^T T)``, :class:`~pmuse_opt.linalg.chordal.ChordalPlan`) carries every
matrix: the posterior information ``G = J^T diag(s^{-2}) J + Λ_pred`` (the gain matrix at the
solution), the posterior covariance on ``F`` (its selected inverse), the process noise's
covariance ``Q = T^{-1} diag(d) T^{-T}`` on ``F`` (the selected inverse of
``T^T diag(d)^{-1} T``, every row floored at ``rho max(d)``, recomputed with the current
``d`` at each relinearization and sudden change) and the predicted covariance
``C = P + f dt Q`` on ``F``.  The prior is the maximum-determinant completion of ``C``
(:meth:`~pmuse_opt.linalg.chordal.ChordalPlan.completion`): the information matrix
``Λ_pred = (I + L') D' (I + L')^T`` on ``F`` whose inverse keeps every entry of ``C`` on
``F``; it enters the WLS as the linear pseudo-measurements
``D'^{1/2} (I + L')^T P (x - x_{pred}) = 0`` of the bus voltages, and Gauss–Newton (one
step for linear rows) solves it on ``F``.  Exact when the information stays on ``F`` (no
process noise, or decoupled layouts: the tests compare it with the dense form); otherwise
the correlations outside ``F`` are the ones of the maximum-entropy prior.  The normalised
innovations use ``S_ii = J_i C J_i^T + s_i^2`` (exact: ``C`` is carried exactly on ``F``);
bad data is the largest of them over the threshold (the dense form's whitened residuals and
its one-noise-row GLR need the full ``S``), left out of the posterior by a rank-one
downdate; within ``settle`` steps of a change a candidate below ``SETTLE_FACTOR`` times the
threshold is left alone.  NEES is ``e^T G e``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from numbers import Integral, Real
from types import MappingProxyType

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.linalg.blas import dsyrk
from scipy.linalg.lapack import dpotrf, dtrtri, dtrtrs
from scipy.sparse.csgraph import structural_rank
from scipy.sparse.linalg import splu

from .build import build_model
from .errors import MeasurementError, ModelError
from .linalg.chordal import ChordalPlan, RowPairs
from .estimator import SeriesResult
from .measurement_files import VM_MAX, MeterSeries, time_text
from .measurements import PHASOR_KINDS, SQUARED_KINDS, MeasurementSet, float_or_inf
from .network import Network

__all__ = ["Tracker", "TrackStep", "voltage_phasor_rows", "TRANSITIONS", "FORMS", "SPACES", "SCAN_MATCHINGS",
           "NOISE_PRIORS", "NOISE_SPLITS", "SPLIT_EVERY", "COMMON_MODES", "COMMON_TARGET",
           "COMMON_CAP", "COMMON_FLOOR",
           "DENSE_MAX_N",
           "AUTO_DENSE_MAX_N", "SETTLE_FACTOR", "SLOPE_INIT", "P0_SLOPE",
           "CONSISTENCY_OPTIONS", "spec_rows"]

TRANSITIONS = ("random-walk", "holt", "trend")
SCAN_MATCHINGS = ("additive", "scale")
NOISE_PRIORS = ("uniform", "load")
NOISE_SPLITS = ("none", "prior")
#: ``noise_split="prior"``: PMU frames between recomputations of the rows' shares ``e``
#: (one frame in 15 pays for it; 0.5 s at 30 Hz, ``e`` moves with ``d`` and ``P``).
SPLIT_EVERY = 15
COMMON_MODES = ("none", "load")
#: ``common_mode="load"``: the mean of the common mode's normalised innovation square ``u``
#: (chi-square(1), mean 1, for a consistent filter) above which its slope noise ``q_s``
#: grows.  With ``q_s`` at its floor the paper's scenario (the closest variant, seeds 0-7)
#: has a mean ``u`` of 1.54-1.73, case14's 30 % ramp of every load over 5 s 8.8.
COMMON_TARGET = 2.5
#: ``common_mode="load"``: the cap on one frame's ``u`` in the update of ``log q_s``.
COMMON_CAP = 21.0
#: ``common_mode="load"``: the common slope noise ``q_s``'s start and floor (1 / s^3: the
#: variance of the relative demand's slope, (1 / s)^2, per second).
COMMON_FLOOR = 1e-8
FORMS = ("auto", "dense", "information")
SPACES = ("injection", "voltage")
#: most unknowns (2N) of a tracked network: the covariance is dense.
DENSE_MAX_N = 1200
#: most unknowns (2N) for which ``form="auto"`` keeps the dense covariance (100 buses): on
#: the scenario of ``benchmarks/tracking.py`` the dense form had the lower error on case30
#: and case57, the two forms the same on case118 (the information form 3x faster), the
#: information form on case300.
AUTO_DENSE_MAX_N = 200
#: factor on the bad-data threshold within ``settle`` steps of a sudden change.
SETTLE_FACTOR = 1.5
#: floors ``rho * max(d)`` tried in turn on the noise rows when ``T^T diag(d)^{-1} T`` is
#: factored (information form): its condition number grows with ``max(d) / min(d)``.
NOISE_FLOOR_RATIOS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2)
#: information form: the noise rows with the largest ``|a_j|`` whose ``b_j`` is computed
#: when a sudden change is located (two sparse solves each).
LOCATE_CANDIDATES = 32
#: steps after which the transition map ``M`` is relinearized even without nonlinear rows.
RELINEARIZE_EVERY = 30
#: ``transition="trend"``: initial slope noise rows ``d_v`` when identified on line
#: (p.u.^2 / s^3) and initial variance of the slopes ((p.u. / s)^2).
SLOPE_INIT = 1e-5
P0_SLOPE = 1e-3
#: The dense form's options closest to the consistency goal (``Tracker(net, layout,
#: **CONSISTENCY_OPTIONS)``): the local linear trend with priors tied to the level noise,
#: relinearization on the linearization error, scale matching at the scans, load-shaped
#: noise priors, each noise row learning by its own share and the loads' common slope.
#: Tuned on seeds 0-7 of the paper's scenario, confirmed on held-out seeds
#: (``benchmarks/tracking_consistency.py``; docs/tracking.md, "Consistency per phase").
#: The scenario's ``"tracking"`` estimator runs with them wherever ``form="auto"`` is
#: dense; :class:`Tracker`'s own defaults stay the random walk, which serves both forms.
CONSISTENCY_OPTIONS = MappingProxyType({
    "transition": "trend", "q_init": 1e-6, "adapt_rate": 0.05, "slope_horizon": 2.0,
    "linearization_tol": 1.0, "scan_matching": "scale", "noise_prior": "load",
    "noise_split": "prior", "common_mode": "load"})


#: a PMU voltage phasor below this magnitude (p.u.) is a dropout, not a reading
DROPOUT_VM = 0.1


def voltage_phasor_rows(layout) -> tuple[np.ndarray, np.ndarray]:
    """``(re, im)``: the ``v_re`` rows of ``layout`` that have a ``v_im`` row at their bus,
    and those ``v_im`` rows, pair by pair (each PMU's voltage phasor, whose magnitude
    :data:`DROPOUT_VM` tests)."""
    kind, bus = np.asarray(layout.kind), np.asarray(layout.bus)
    im_of = {int(bus[i]): int(i) for i in np.flatnonzero(kind == "v_im")}
    re = [int(i) for i in np.flatnonzero(kind == "v_re") if int(bus[i]) in im_of]
    return (np.array(re, dtype=np.int64),
            np.array([im_of[int(bus[i])] for i in re], dtype=np.int64))


def _dropout_groups(net, layout, linear):
    """For each bus with a PMU voltage phasor (:func:`voltage_phasor_rows`): its two rows and
    every phasor row located there (the voltage and the currents metered at that bus)."""
    re_row, im_row = voltage_phasor_rows(layout)
    at = layout.located_at(net)
    return re_row, im_row, [np.flatnonzero(linear & (at == at[i])) for i in re_row]


class _LeaveOut(Exception):
    """Rows of a scan to leave out as gross errors (:meth:`Tracker._screen_scan`)."""

    def __init__(self, rows):
        super().__init__()
        self.rows = rows


class _NotConverged(Exception):
    """A scan's Gauss–Newton reached ``max_iter`` (:meth:`Tracker.step` retakes the step
    without the scan's rows)."""


@dataclass(frozen=True, eq=False)
class TrackStep:
    """The filter's answer at one step.

    Attributes
    ----------
    t : float
    V : ndarray of complex, (N,)
        Posterior bus voltages.
    state : ndarray, (2N,)
        ``[v_re; v_im]``.
    covariance_diag : ndarray, (2N,)
        Posterior variances of the coordinates (diagonal of ``P``).
    innovation, normalized_innovation : ndarray, (len(layout),)
        ``nu_i`` and ``nu_i / sqrt(S_i)`` of the rows present at this step (NaN elsewhere).
    flagged : ndarray of bool, (len(layout),)
        Rows flagged as bad data and left out of this step: a PMU row over the threshold,
        a scan's other row over it at the prediction (at most ``max_flagged`` of them,
        :meth:`Tracker._screen_scan`), or every row of a scan that did not converge
        (``converged``).
    sudden_change : bool
        Whether the step was taken for a change of state (module docstring: several PMU
        rows over the threshold, or one explained better by a step of one noise row);
        the process noise was raised.  The dense form may flag one PMU row in such a
        step too: bad data arriving with a change that one noise row explains.
    alarm : bool
        The monitor's alarm passed to :meth:`Tracker.step`.
    process_noise : float
        Mean of the noise rows ``d`` (p.u.^2 per second) times the step's factor (alarm
        inflation, sudden-change raise).
    nees : float
        ``(x - x_true)^T P^{-1} (x - x_true)`` when ``truth`` was given (chi-square with 2N
        degrees of freedom for a consistent filter), else NaN.
    iterations : int
        Gauss–Newton iterations of the update (1 for a Kalman update of linear rows).
    converged : bool
        False when a scan's Gauss–Newton did not converge in ``max_iter`` iterations: its
        rows do not fit the prediction (a unit error, a sign convention, a wrong layout).
        The step was then taken again from the same state with the step's PMU rows only,
        and the scan's rows are ``flagged`` (left out).
    """

    t: float
    V: np.ndarray = field(repr=False)
    state: np.ndarray = field(repr=False)
    innovation: np.ndarray = field(repr=False)
    normalized_innovation: np.ndarray = field(repr=False)
    flagged: np.ndarray = field(repr=False)
    sudden_change: bool = False
    alarm: bool = False
    process_noise: float = 0.0
    nees: float = float("nan")
    iterations: int = 0
    converged: bool = True
    _factors: tuple = field(default=(None, None), repr=False)

    @property
    def covariance_diag(self) -> np.ndarray:
        """Posterior variances of the coordinates, ``diag(T^{-1} P_y T^{-T})`` (computed on
        first access: it is not needed to run the filter)."""
        cached = self.__dict__.get("_cov_diag")
        if cached is None:
            Py, Tinv = self._factors
            cached = np.diag(Py).copy() if Tinv is None else _rowdiag(Tinv, Py)
            object.__setattr__(self, "_cov_diag", cached)
        return cached


def spec_rows(net: Network) -> MeasurementSet:
    """The power-flow specification rows of ``net`` (the noise rows of ``space="injection"``).

    ``p_inj``, ``q_inj`` at PQ buses (type 1, and 4), ``p_inj``, ``vm2`` at PV buses (type
    2), ``vm2`` at the slack, in ``net.bus_ids`` order: 2N - 1 rows (values 0, sigma 1).
    """
    types = {int(b): int(t) for b, t in zip(net.ppc["bus"][:, 0], net.ppc["bus"][:, 1])}
    recs = []
    for b in net.bus_ids:
        b = int(b)
        if b == net.slack_bus:
            kinds = ("vm2",)
        elif types.get(b, 1) == 2:
            kinds = ("p_inj", "vm2")
        else:
            kinds = ("p_inj", "q_inj")
        recs += [{"kind": k, "bus": b, "value": 0.0, "sigma": 1.0} for k in kinds]
    return MeasurementSet.from_records(recs)


def _load_rows(net: Network, spec: MeasurementSet) -> np.ndarray:
    """``L_i``: the case's ``PD`` (``p_inj`` rows) or ``QD`` (``q_inj`` rows) of the bus of
    each noise row of ``spec`` in p.u., 0 for the ``|V|^2`` rows."""
    bus = np.asarray(net.ppc["bus"], dtype=float)
    loads = {int(b): (pd, qd) for b, pd, qd in zip(bus[:, 0], bus[:, 2], bus[:, 3])}
    return np.array([loads[int(b)][0] if k == "p_inj" else loads[int(b)][1] if k == "q_inj"
                     else 0.0 for k, b in zip(spec.kind, spec.bus)]) / net.base_mva


def _load_shape(net: Network, spec: MeasurementSet) -> np.ndarray:
    r"""``L_i^2 / \overline{L^2}`` of the noise rows ``spec`` (:func:`spec_rows`): ``L_i``
    the case's ``PD`` (``p_inj`` rows) or ``QD`` (``q_inj`` rows) of the row's bus in p.u.,
    0 for the ``|V|^2`` rows; ``\overline{L^2}`` the mean over the rows with ``L_i != 0``
    (``noise_prior="load"``).  A case without any load is refused (:class:`ModelError`)."""
    L = _load_rows(net, spec)
    w = L * L
    if not np.any(w > 0):
        raise ModelError(f"Tracker `noise_prior='load'` shapes the noise rows by the loads "
                         f"(PD, QD) of {net.name}; expected at least one bus with a load, "
                         f"got none")
    return w / w[w > 0].mean()


def _load_pattern(net: Network, spec: MeasurementSet) -> np.ndarray:
    r"""The loads' common mode ``c`` in the noise rows ``spec`` (:func:`spec_rows`),
    ``c_i = -L_i``: ``L_i`` the case's ``PD`` (``p_inj`` rows) or ``QD`` (``q_inj`` rows) of
    the row's bus in p.u., 0 for the ``|V|^2`` rows; every load scaled by ``1 + lambda``
    (the generators' ``P`` held) moves the specification by ``lambda c``
    (``common_mode="load"``).  A case without any load is refused (:class:`ModelError`)."""
    L = _load_rows(net, spec)
    if not np.any(L != 0):
        raise ModelError(f"Tracker `common_mode='load'` moves the loads (PD, QD) of "
                         f"{net.name} together; expected at least one bus with a load, "
                         f"got none")
    return -L


def _form_note(form_given, net):
    """What ``form="auto"`` chose for ``net``, for the errors of the dense-only options."""
    return (f" (the information form for the {net.n_bus} buses of {net.name})"
            if form_given == "auto" else "")


def _choice(value, name, choices):
    """``value`` if it is one of the strings ``choices``, else ModelError naming ``name``."""
    if not isinstance(value, str) or value not in choices:
        raise ModelError(f"Tracker `{name}` must be one of {choices}; got {value!r}")
    return value


def _injection_buses(value, net):
    """The external bus ids of ``injection_buses`` (a sequence of buses of ``net``) as an
    int64 array; ModelError naming the item otherwise."""
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__") \
            or (isinstance(value, np.ndarray) and value.ndim != 1):
        what = f"array of shape {value.shape}" if isinstance(value, np.ndarray) else \
            type(value).__name__
        raise ModelError(f"Tracker `injection_buses` must be a sequence of bus ids of "
                         f"{net.name}; got {what}")
    ids = []
    for b in value:
        if isinstance(b, (bool, np.bool_)) or not isinstance(b, Integral) \
                or int(b) not in net.bus_index:
            raise ModelError(f"Tracker `injection_buses` must hold bus ids of {net.name} "
                             f"(integers {int(net.bus_ids.min())}..{int(net.bus_ids.max())}); "
                             f"got {b!r}")
        ids.append(int(b))
    return np.unique(np.array(ids, dtype=np.int64))


def _positive(value, name, *, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Real) \
            or not np.isfinite(value) or not value > 0:
        raise ModelError(f"Tracker `{name}` must be a positive finite number; got {value!r}")
    return float(value)


def _one_row_weights(a, b, ok):
    """Profile-likelihood weights ``w_j ~ exp(a_j^2 / 2 b_j)`` of "one step, in noise row
    j" over the rows ``ok`` (0 elsewhere), normalised to sum 1."""
    glr = np.where(ok, a ** 2 / np.where(ok, b, 1.0), -np.inf)
    w = np.exp(0.5 * (glr - glr.max()))
    return w / w.sum()


@dataclass(frozen=True, eq=False)
class _Rows:
    """The rows present at a step (:meth:`Tracker._pattern`)."""

    key: bytes
    rows: np.ndarray
    linear: bool
    has_phasor: bool
    pmu: np.ndarray
    all_pmu: bool
    s2: np.ndarray
    squared: np.ndarray


@njit(cache=True)
def _trend_predict(P, n, k, dt, q, d, ds, c, qc):
    r"""``F P F^T + q diag(d, 0, d_v) + qc [0; c] [0; c]^T`` for ``F = [[I, dt E], [0, I]]``
    (``E`` takes the ``k`` slopes, rows ``n..n+k-1`` of ``P``, onto the first ``k`` rows
    of ``y``; ``c`` the loads' common mode on the slopes, ``common_mode="load"``, empty
    without it), as a new array in one pass, and the diagonal of
    ``F P F^T + qc [0; c] [0; c]^T`` (the identification's reference: the slopes' own rows
    ``d_v`` are identified apart from the common part): the rows ``X = P + dt E P_{s,:}``,
    then the columns ``X + dt X_{:,s} E^T``, i.e. the operations of
    ``X[:k] += dt * P[n:]; X[:, :k] += dt * X[:, n:]`` on a copy ``X``, then ``q d`` and
    ``q d_v`` added to the diagonal and ``X[n:, n:] += qc * np.outer(c, c)`` (the rows
    with ``c_i = 0`` skipped; unsigned indices: no negative-index test in the loops)."""
    m, n, k = np.uint64(P.shape[0]), np.uint64(n), np.uint64(k)
    out = np.empty_like(P)
    for i in range(k):          # the noise rows: their slopes' rows added, then the columns
        for j in range(k):
            out[i, j] = (P[i, j] + dt * P[n + i, j]) + dt * (P[i, n + j] + dt * P[n + i, n + j])
        for j in range(k, m):
            out[i, j] = P[i, j] + dt * P[n + i, j]
    for i in range(k, m):       # the other rows: the columns only
        for j in range(k):
            out[i, j] = P[i, j] + dt * P[i, n + j]
        for j in range(k, m):
            out[i, j] = P[i, j]
    base = np.empty(m)
    for i in range(m):
        base[i] = out[i, i]
    for i in range(k):
        out[i, i] += q * d[i]
        out[n + i, n + i] += q * ds[i]
    for i in range(c.size):     # the loads' common slope
        qi = qc * c[i]
        if qi != 0.0:
            for j in range(c.size):
                out[n + i, n + j] += qi * c[j]
            base[n + i] += qi * c[i]
    return out, base


@njit(cache=True)
def _trend_state(x, Tinv, v, dt):
    r"""``x + T^{-1} [v; 0] dt`` (the trend's predicted state: ``y`` moves by ``E v dt``) as a
    new array, in one pass over the first ``v.size`` columns of ``T^{-1}``."""
    out = x.copy()
    for i in range(x.size):
        acc = 0.0
        for j in range(v.size):
            acc += Tinv[i, j] * (v[j] * dt)
        out[i] += acc
    return out


#: an empty pattern (``_trend_predict`` without the common mode)
_NO_ROWS = np.zeros(0)
_NO_ROWS.setflags(write=False)


@njit(cache=True)
def _walk_predict(P, q, d):
    """``P + q diag(d, 0)`` (``d`` on the first ``d.size`` coordinates) as a new array,
    and the diagonal of ``P``."""
    out = P.copy()
    base = np.empty(P.shape[0])
    for i in range(P.shape[0]):
        base[i] = out[i, i]
    for i in range(d.size):
        out[i, i] += q * d[i]
    return out, base


@njit(cache=True)
def _whiten(Ci, nu, S):
    r"""From the inverse ``C^{-1}`` of the lower Cholesky factor of ``S`` (``S = C C^T``;
    lower triangular, the upper triangle not read): ``w = C^{-1} nu``,
    ``u = C^{-T} w = S^{-1} nu``, the whitened residuals ``r_j = u_j / sqrt((S^{-1})_jj)``
    with ``(S^{-1})_jj = sum_{i >= j} (C^{-1})_ij^2``, and ``S``'s diagonal and its square
    root, in one pass over ``C^{-1}``'s columns (the operations of ``w = Ci @ nu;
    u = Ci.T @ w`` and the sums)."""
    m = nu.size
    w = np.zeros(m)
    for q in range(m):          # w += C^{-1}[:, q] nu_q (column q is zero above row q)
        a = nu[q]
        for i in range(q, m):
            w[i] += Ci[i, q] * a
    u = np.empty(m)
    r = np.empty(m)
    sd = np.empty(m)
    sq = np.empty(m)
    for j in range(m):
        acc = 0.0
        ss = 0.0
        for i in range(j, m):
            acc += Ci[i, j] * w[i]
            ss += Ci[i, j] * Ci[i, j]
        u[j] = acc
        r[j] = acc / np.sqrt(ss)
        sd[j] = S[j, j]
        sq[j] = np.sqrt(S[j, j])
    return w, u, r, sd, sq


@njit(cache=True)
def _screen(nu, sqS, r, pmu, thr):
    r"""The step's tests on its innovations in one pass: the number of PMU rows (``pmu``)
    with ``|nu_i| > thr sqrt(S_ii)`` (``sqS``), and the PMU row ``i`` of the largest
    whitened residual ``|r_i|`` with that value (the first of equal ones, a NaN the
    largest, as in ``np.argmax``: row 0 and 0.0 when no row is a PMU row; -1 without
    rows): the operations of ``count_nonzero(pmu & (|nu| > thr sqS))`` and
    ``argmax(where(pmu, |r|, 0))``."""
    count = 0
    worst = -1
    best = 0.0
    for i in range(nu.size):
        a = abs(r[i]) if pmu[i] else 0.0
        if pmu[i] and abs(nu[i]) > thr * sqS[i]:
            count += 1
        if worst < 0 or (best == best and (a > best or a != a)):
            worst, best = i, a
    return count, worst, best


@njit(cache=True)
def _spread(m, rows, nu, nin, flagged, x):
    """The rows' ``nu``, ``nin`` and ``flagged`` spread over the ``m`` rows of the layout
    (NaN, NaN and False elsewhere), the complex voltages ``x[:N] + j x[N:]`` and a copy
    of ``x``, in one pass (:meth:`Tracker._result`)."""
    inn = np.full(m, np.nan)
    ninn = np.full(m, np.nan)
    flg = np.zeros(m, dtype=np.bool_)
    for j in range(rows.size):
        i = rows[j]
        inn[i] = nu[j]
        ninn[i] = nin[j]
        flg[i] = flagged[j]
    N = x.size // 2
    V = np.empty(N, dtype=np.complex128)
    for i in range(N):
        V[i] = complex(x[i], x[N + i])
    return inn, ninn, flg, V, x.copy()


@njit(cache=True)
def _mirror_upper(P):
    """``P``'s upper triangle copied onto its lower one, in place, row by row (after BLAS
    ``dsyrk`` updated one triangle)."""
    m = P.shape[0]
    for i in range(1, m):
        for j in range(i):
            P[i, j] = P[j, i]


@njit(cache=True)
def _match_rows(raw, a, g, floor, held, hv, P, base, dy, dt, off, e, r0):
    r"""One step of the on-line identification of noise rows from Myers–Tapley's additive
    estimates ``num_i = (dy_j^2 + P_jj - base_j) / dt`` (``j = off + i``: ``P`` the
    posterior, ``base`` the diagonal of the propagated prior) with the rows' shares ``e``
    (``noise_split``; 1 without it): the smoothed rows
    ``raw' = (1 - a) raw + a (e num + (1 - e) r0)`` (``r0`` the rows' prior level) and
    ``d = max(g raw', floor)`` with ``d[held] = hv``.  Returns ``(raw', d)``, new arrays:
    the operations of the numpy expressions they replace, in one pass."""
    m = raw.size
    new = np.empty(m)
    d = np.empty(m)
    b = 1.0 - a
    for i in range(m):
        j = off + i
        num = (dy[j] * dy[j] + (P[j, j] - base[j])) / dt
        ri = b * raw[i] + a * (e[i] * num + (1.0 - e[i]) * r0[i])
        new[i] = ri
        v = g * ri
        d[i] = floor if v < floor else v     # np.maximum (NaN kept)
    for h in held:
        d[h] = hv
    return new, d


@njit(cache=True)
def _finite(z):
    """``isfinite(z)`` and the index of the first infinite entry (-1: none)."""
    present = np.empty(z.size, dtype=np.bool_)
    first_inf = -1
    for i in range(z.size):
        v = z[i]
        f = np.isfinite(v)
        present[i] = f
        if not f and first_inf < 0 and v == v:
            first_inf = i
    return present, first_inf


@njit(cache=True)
def _remainder_ratio(ptr, a, b, c, x, xl, P):
    r"""``sum_r e_r^2 / max(P_rr, 1e-300)`` over the rows ``r`` of a quadratic model
    (its stored forms ``ptr, a, b, c`` as :func:`~pmuse_opt.model_kernels.evaluate` takes
    them: ``h_r(z) = sum_q c_q z_{a_q} z_{b_q}`` over ``z = (x; 1)``), where
    ``e = h(x) - h(x_l) - J_h(x_l) (x - x_l)``: for a quadratic ``h`` exactly its quadratic
    part at ``d = x - x_l``, ``e_r = sum_q c_q z_{a_q} z_{b_q}`` with ``z = (d; 0)`` (the
    constant and linear terms cancel), in one pass without forming ``e``."""
    n = x.size
    d = np.zeros(n + 1)
    for i in range(n):
        d[i] = x[i] - xl[i]
    total = 0.0
    for r in range(ptr.size - 1):
        acc = 0.0
        for q in range(ptr[r], ptr[r + 1]):
            acc += c[q] * (d[a[q]] * d[b[q]])
        p = P[r, r]
        # np.maximum(p, 1e-300): a NaN variance stays NaN (the ratio is then no test)
        total += acc * acc / (p if (p > 1e-300 or p != p) else 1e-300)
    return total


def _real_array(value):
    """``value`` as a new float array, or None when it is not real numbers (complex, text,
    objects without a float value, ints beyond the float range)."""
    try:
        a = np.asarray(value)
        if a.dtype.kind in "cUSVMm":
            return None
        return np.array(a, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return None


def _kind_note(value):
    """What an array that is not real numbers holds, for the message (or empty)."""
    try:
        kind = np.asarray(value).dtype.kind
    except (TypeError, ValueError):
        return " (not an array of numbers)"
    return {"c": " (complex)", "U": " (text)", "S": " (text)", "V": " (records)",
            "M": " (dates)", "m": " (time deltas)",
            "O": " (objects without a float value, or ints beyond the float range)"}.get(kind, "")


def _diag_view(A):
    """A writeable view of the diagonal of the square array ``A``."""
    if A.flags.c_contiguous:
        return A.reshape(-1)[::A.shape[0] + 1]
    return np.einsum("ii->i", A)


def _rowdiag(A, B):
    """``diag(A B A^T)`` for dense ``A`` (m x n) and ``B`` (n x n)."""
    return np.einsum("ij,ij->i", A @ B, A)


def _check_finite_state(x: np.ndarray, net, what: str) -> None:
    """:class:`ModelError` naming the first non-finite entry of a state ``[v_x; v_y]``."""
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        i, N = int(bad[0]), x.size // 2
        raise ModelError(f"{what} must be finite; entry {i} (the "
                         f"{'real' if i < N else 'imaginary'} part at bus "
                         f"{int(net.bus_ids[i % N])}) is {x[i]}")


class Tracker:
    """Tracking state estimator over a fixed measurement layout (see the module docstring).

    Parameters
    ----------
    net : Network, or an object with ``net`` and ``layout`` attributes (an
        :class:`~pmuse_opt.Estimator`: its network, layout and model are used)
    layout : MeasurementSet
        Every row that may arrive at a step, in the order of the ``values`` vectors of
        :meth:`step` (e.g. ``MeasurementSet.concat([scada, pmu])``).  Must contain PMU
        phasors (they fix the angle reference); correlated pairs are not supported.
    transition : {"random-walk", "holt", "trend"}
        ``"trend"``: the local linear trend (module docstring), dense form only.
    process_noise : float or array_like, optional
        The noise rows ``d`` (p.u.^2 per second, finite, non-negative): one number for every
        row, or one per row
        (2N - 1 in injection space, in the order of :func:`spec_rows`; 2N in voltage
        space).  None: identified on line, starting at ``q_init`` for every row.
    slope_noise : float or array_like, optional
        ``transition="trend"``: the slope noise rows ``d_v`` (p.u.^2 / s^3), as
        ``process_noise``; None: identified on line from :data:`SLOPE_INIT`.  The held
        rows (``hold_constant``) have no slope: their ``d_v`` is 0 whatever is given.
    slope_horizon : float, optional
        ``transition="trend"``: the horizon ``tau`` (s) of the slopes' prior (module
        docstring): initial slope variance ``d_0 / tau`` and, when ``slope_noise`` is None,
        initial slope noise ``3 d_0 / tau^2`` per row.  None (default): :data:`P0_SLOPE`
        and :data:`SLOPE_INIT` for every row.
    space : {"injection", "voltage"}
        Where the random walk lives (module docstring).
    x0 : ndarray (2N,) or (N,) complex, optional
        Initial state ``[v_x; v_y]`` or the N complex bus voltages (default the flat
        start); its variance is ``p0`` per coordinate.
    p0, q_init, q_min : float
        Initial variance; initial and smallest identified noise rows.
    noise_prior : {"uniform", "load"}
        Where the identified noise rows start (``process_noise=None``): ``"uniform"``
        (default), ``q_init`` on every row; ``"load"`` (injection space), ``q_init`` times the
        row's squared load over the mean squared load of the loaded rows, ``q_min`` for a
        row without load (module docstring, "Innovations, bad data, process noise").  With
        ``slope_horizon`` the slopes' prior follows the rows' own ``d_0``.
    noise_split : {"none", "prior"}
        ``"none"`` (default): every row of the on-line identification moves at
        ``adapt_rate``.  ``"prior"`` (dense form, identified noise): on PMU frames a row
        learns at ``adapt_rate`` times its share ``e_i`` of what the frame tells about its
        own step apart from the other rows', and returns to its prior level at
        ``adapt_rate`` times ``1 - e_i`` (module docstring, "Innovations, bad data, process
        noise").
    common_mode : {"none", "load"}
        ``"none"`` (default): the slopes' noise is diagonal.  ``"load"``
        (``transition="trend"``, injection space): the slopes' noise also has the rank-one
        part ``q_s c c^T`` of every load moving together (``c`` the case's ``-PD``,
        ``-QD`` in p.u.), ``q_s`` raised from :data:`COMMON_FLOOR` when the PMU frames'
        innovations along the loads' common move exceed :data:`COMMON_TARGET` times their
        model variance (module docstring, "The loads' common slope"); the property
        ``common_noise`` holds the current ``q_s`` (0 without the option; a value set there
        must be a positive finite number, :class:`ModelError` otherwise).
    injection_buses : sequence of int
        External ids of buses with an injection the case's tables do not list (a wind
        farm connected at a bus without load or generator): ``hold_constant`` does not
        hold their ``P`` and ``Q`` rows, which are identified as the other rows are
        (default none; with ``noise_prior="load"`` they start at ``q_min``, having no
        load to shape them).  Where nothing is held (``space="voltage"``,
        ``hold_constant=False``) it changes nothing.  An id that is not a bus of ``net``,
        or anything but a one-dimensional sequence of ids, is refused
        (:class:`ModelError`).
    threshold : float
        Bad-data threshold on ``|normalised innovation|`` (default 4.5).
    max_flagged : int
        More PMU rows over the threshold than this in one step is a sudden change
        (default 1: one gross value is bad data, two at once are a change of state).
    settle : int
        Steps after a sudden change during which bad data needs ``SETTLE_FACTOR`` times
        the threshold (default 15, 0.5 s at 30 Hz).
    beta : float
        Holt's trend smoothing in (0, 1].
    adapt_rate : float
        ``a`` of the on-line process-noise identification, in (0, 1].
    alarm_inflation : float
        Factor on the process noise of a step at which the monitor alarms (>= 1).
    hold_constant : bool
        Keep the noise of the zero-injection and ``|V|^2`` set-point rows at 0 (``q_min``
        without the dense form's ``project_held``; identified noise in injection space
        only; see ``held_ratio``).
    innovation_rate : float
        ``a_g`` in [0, 1] of the innovation-based level of the identified noise.
    held_ratio : float
        In [0, 1): the held rows (``hold_constant``) get ``max(q_min, held_ratio max(d))``
        instead of 0 or ``q_min`` (``hold_constant``; default 0).
    project_held : bool
        Dense form, injection space with ``hold_constant``: at each relinearization put the
        held rows back where the filter believes them (module
        docstring, "Held rows"); default True.  The information form does not project.
    relinearize_settle : bool
        Dense form: relinearize ``T`` at every step from a sudden change until ``settle``
        steps after it (else every :data:`RELINEARIZE_EVERY` steps and at nonlinear
        steps).  After a fast change of state the held rows' linearization error
        ``s_H(x) - s_H(x_lin) - T_H (x - x_lin)`` otherwise enters the filter as an
        error in coordinates it holds nearly fixed (an optimistic covariance).
    linearization_tol : float, optional
        Dense form, injection space: also relinearize ``T`` (and project the held rows)
        after a step whose linearization error since the last linearization,
        ``e = s(x) - s(x_l) - T_s (x - x_l)``, has ``sum_i e_i^2 / P_{y,ii}`` over this
        value (module docstring, "Held rows"); None (default): never.
    scan_matching : {"additive", "scale"}
        How a step with nonlinear rows (a scan) enters the on-line identification of the
        noise rows ``d`` (and ``d_v``): ``"additive"`` (default), Myers–Tapley's rule as at
        every step; ``"scale"``, ``d_i dy_i^2 / Delta_i`` with ``Delta_i`` the variance the
        step removed from row ``i`` (module docstring, "Innovations, bad data, process
        noise").
    max_iter : int
    tol : float
        Gauss–Newton stops when ``||dx||_inf < tol``.
    form : {"auto", "dense", "information"}
        The dense covariance, or the information form on a chordal pattern (module
        docstring); ``"auto"``: dense up to :data:`AUTO_DENSE_MAX_N` coordinates (100 buses).

    Raises
    ------
    ModelError, MeasurementError
        On an invalid argument, before any work.
    """

    def __init__(self, net, layout=None, *, transition="random-walk", process_noise=None,
                 space="injection", x0=None, p0=1.0, q_init=1e-4, q_min=1e-10,
                 threshold=4.5, max_flagged=1, beta=0.1, adapt_rate=0.02,
                 alarm_inflation=10.0, max_iter=20, tol=1e-10, hold_constant=True,
                 innovation_rate=0.01, settle=15, form="auto", held_ratio=0.0,
                 project_held=True, slope_noise=None, relinearize_settle=False,
                 slope_horizon=None, linearization_tol=None, scan_matching="additive",
                 noise_prior="uniform", noise_split="none", common_mode="none",
                 injection_buses=()):
        model = None
        if hasattr(net, "net") and hasattr(net, "layout"):
            if layout is not None:
                raise ModelError(f"Tracker: a {type(net).__name__} carries its network and "
                                 "layout; pass it alone (Tracker(estimator, ...)) or a "
                                 "Network and a layout")
            model = getattr(net, "model", None)    # an Estimator's model: not built again
            net, layout = net.net, net.layout
        if not isinstance(net, Network):
            raise ModelError(f"Tracker `net` must be a Network (or an estimator plan with "
                             f"`net` and `layout`); got {type(net).__name__}")
        if not isinstance(layout, MeasurementSet):
            raise MeasurementError(f"Tracker `layout` must be a MeasurementSet; got "
                                   f"{type(layout).__name__}")
        if layout.has_pairs:
            raise MeasurementError("Tracker `layout` has correlated pairs (partner/rho); the "
                                   "tracker weighs rows independently, expected none (polar "
                                   "PMU phasors: read_measurements(..., correlated=False) "
                                   "keeps their marginal sigmas)")
        if not layout.has_phasor:
            raise MeasurementError("Tracker `layout` has no PMU phasor: the angle reference "
                                   "would be free; expected at least one v_re/v_im/i_re/i_im")
        _choice(form, "form", FORMS)
        form_given = form
        if form == "auto":
            form = "dense" if 2 * net.n_bus <= min(AUTO_DENSE_MAX_N, DENSE_MAX_N) \
                else "information"
        if form == "dense" and 2 * net.n_bus > DENSE_MAX_N:
            raise ModelError(f"Tracker form='dense' keeps a dense covariance of the 2N = "
                             f"{2 * net.n_bus} coordinates of {net.name}; at most "
                             f"{DENSE_MAX_N} (networks of up to {DENSE_MAX_N // 2} buses); "
                             f"use form='information'")
        self.form = form
        _choice(transition, "transition", TRANSITIONS)
        if transition == "trend" and form != "dense":
            raise ModelError(f"Tracker transition='trend' keeps the slopes in the dense "
                             f"covariance: it needs form='dense' (networks of up to "
                             f"{DENSE_MAX_N // 2} buses); got form={form_given!r}"
                             f"{_form_note(form_given, net)}; pass form='dense'")
        _choice(space, "space", SPACES)
        self.p0 = _positive(p0, "p0")
        self.q_min = _positive(q_min, "q_min")
        q_init = _positive(q_init, "q_init")
        self.threshold = _positive(threshold, "threshold")
        self.alarm_inflation = _positive(alarm_inflation, "alarm_inflation")
        if self.alarm_inflation < 1:
            raise ModelError(f"Tracker `alarm_inflation` must be >= 1; got {alarm_inflation}")
        for name, v in (("beta", beta), ("adapt_rate", adapt_rate)):
            if _positive(v, name) > 1:
                raise ModelError(f"Tracker `{name}` must be in (0, 1]; got {v}")
        for name, v, lo in (("max_flagged", max_flagged, 0), ("max_iter", max_iter, 1),
                            ("settle", settle, 0)):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, Integral) or v < lo:
                raise ModelError(f"Tracker `{name}` must be an integer >= {lo}; got {v!r}")
        self.tol = _positive(tol, "tol")
        self.net, self.layout, self.transition, self.space = net, layout, transition, space
        self.beta, self.adapt_rate = float(beta), float(adapt_rate)
        if isinstance(innovation_rate, (bool, np.bool_)) or not isinstance(innovation_rate, Real) \
                or not 0 <= innovation_rate <= 1:
            raise ModelError(f"Tracker `innovation_rate` must be a number in [0, 1]; got "
                             f"{innovation_rate!r}")
        self.innovation_rate = float(innovation_rate)
        if isinstance(held_ratio, (bool, np.bool_)) or not isinstance(held_ratio, Real) \
                or not 0 <= held_ratio < 1:
            raise ModelError(f"Tracker `held_ratio` must be a number in [0, 1); got "
                             f"{held_ratio!r}")
        self.held_ratio = float(held_ratio)
        for name, v in (("hold_constant", hold_constant), ("project_held", project_held),
                        ("relinearize_settle", relinearize_settle)):
            if not isinstance(v, (bool, np.bool_)):
                raise ModelError(f"Tracker `{name}` must be True or False; got {v!r}")
        self.project_held = bool(project_held)
        self.relinearize_settle = bool(relinearize_settle)
        if linearization_tol is not None:
            linearization_tol = _positive(linearization_tol, "linearization_tol")
        for name, on in (("relinearize_settle", self.relinearize_settle),
                         ("linearization_tol", linearization_tol is not None)):
            if on and (form != "dense" or space != "injection"):
                raise ModelError(f"Tracker `{name}` relinearizes the dense form's injection "
                                 f"coordinates; got form={form!r}, space={space!r} "
                                 f"(expected form='dense', space='injection')")
        self.linearization_tol = linearization_tol
        _choice(scan_matching, "scan_matching", SCAN_MATCHINGS)
        if scan_matching != "additive" and form != "dense":
            raise ModelError(f"Tracker `scan_matching={scan_matching!r}` is of the dense "
                             f"form; got form={form!r} (expected form='dense')")
        self.scan_matching = scan_matching
        _choice(noise_prior, "noise_prior", NOISE_PRIORS)
        if noise_prior != "uniform" and (space != "injection" or process_noise is not None):
            raise ModelError(f"Tracker `noise_prior={noise_prior!r}` shapes the initial "
                             f"identified noise rows of the injection space; got space="
                             f"{space!r}, process_noise "
                             f"{'given' if process_noise is not None else 'None'} "
                             f"(expected space='injection', process_noise=None)")
        self.noise_prior = noise_prior
        _choice(noise_split, "noise_split", NOISE_SPLITS)
        if noise_split != "none" and (form != "dense" or process_noise is not None):
            raise ModelError(f"Tracker `noise_split={noise_split!r}` splits the identified "
                             f"noise rows of the dense form; got form={form_given!r}"
                             f"{_form_note(form_given, net)}, process_noise "
                             f"{'given' if process_noise is not None else 'None'} "
                             f"(expected form='dense', process_noise=None)")
        self.noise_split = noise_split
        _choice(common_mode, "common_mode", COMMON_MODES)
        if common_mode != "none" and (transition != "trend" or space != "injection"):
            raise ModelError(f"Tracker `common_mode={common_mode!r}` adds the loads' common "
                             f"slope to the local linear trend of the injection space; got "
                             f"transition={transition!r}, space={space!r} (expected "
                             f"transition='trend', space='injection')")
        self.common_mode = common_mode
        self.injection_buses = _injection_buses(injection_buses, net)
        self.max_flagged, self.max_iter = int(max_flagged), int(max_iter)
        self.settle = int(settle)
        N = net.n_bus
        self.N, self.n, self.m = N, 2 * N, len(layout)
        self.spec = spec_rows(net) if space == "injection" else None
        self.n_noise = self.n - 1 if space == "injection" else self.n
        self.adaptive = process_noise is None
        if self.adaptive:
            self.d = np.full(self.n_noise, q_init) if noise_prior == "uniform" else \
                np.maximum(q_init * _load_shape(net, self.spec), self.q_min)
            self._d_raw = self.d.copy()
            self._r0 = self.d.copy()       # the rows' prior level (noise_split)
        else:
            self.d = self._noise_rows(process_noise, "process_noise")
        self._e = None                     # noise_split: the rows' shares, and their age
        self._e_age = SPLIT_EVERY
        # _match_rows without noise_split: every share 1 (the prior's level then unused)
        self._no_split = (np.ones(self.n_noise), np.zeros(self.n_noise))
        self.trend_kf = transition == "trend"
        self.slope_adaptive = self.trend_kf and slope_noise is None
        for name, v in (("slope_noise", slope_noise), ("slope_horizon", slope_horizon)):
            if v is not None and not self.trend_kf:
                raise ModelError(f"Tracker `{name}` is for transition='trend'; got "
                                 f"transition={transition!r}")
        tau = _positive(slope_horizon, "slope_horizon", allow_none=True)
        if self.trend_kf:
            # the slopes' prior: the constants, or d_0 / tau and 3 d_0 / tau^2 per row
            d0 = self.d.copy()
            if slope_noise is not None:
                self.ds = self._noise_rows(slope_noise, "slope_noise")
            else:
                self.ds = np.full(self.n_noise, SLOPE_INIT) if tau is None else 3 * d0 / tau ** 2
            self._ds_raw = self.ds.copy()
            pv = np.full(self.n_noise, P0_SLOPE) if tau is None else d0 / tau
        self.model = model if model is not None else build_model(net, layout)
        self._spec_model = build_model(net, self.spec) if self.spec is not None else None
        self.sigma2 = np.asarray(layout.sigma, dtype=float) ** 2
        self.is_pmu = np.asarray(layout.source == "pmu")
        self.is_linear = np.isin(layout.kind, PHASOR_KINDS)
        self._squared = np.isin(layout.kind, SQUARED_KINDS)  # vm2, im2: values >= 0
        # the voltage phasors' parts: at most VM_MAX p.u. (above: kV read as p.u.)
        self._vparts = np.flatnonzero(np.isin(layout.kind, ("v_re", "v_im")))
        self._dropouts = _dropout_groups(net, layout, self.is_linear)
        self._h0 = self.model.evaluate(np.append(np.zeros(self.n), 1.0))  # 0 for phasors
        self._L = None if form == "information" else \
            self.model.jacobian(np.append(np.zeros(self.n), 1.0), dense=True)
        if x0 is None:
            x0 = net.flat_state()
        x0 = np.asarray(x0)
        if np.iscomplexobj(x0) and x0.shape == (self.n // 2,):  # N complex voltages
            x0 = np.concatenate([x0.real, x0.imag])
        if x0.dtype.kind not in "iuf":  # complex of another length, bool, str, object
            raise ModelError(f"Tracker `x0` must be a real vector of length {self.n} (or "
                             f"{self.n // 2} complex voltages); got dtype {x0.dtype}")
        x0 = x0.astype(float)
        if x0.shape != (self.n,):
            raise ModelError(f"Tracker `x0` must be a finite vector of length {self.n}; got "
                             f"shape {x0.shape}")
        _check_finite_state(x0, net, "Tracker `x0`")
        self.x = x0
        # covariance in the coordinates y = T x of the transition (T = I in voltage space);
        # transition="trend": of (y, v), the slopes v of the noise rows after y
        self.Py = np.eye(self.n) * self.p0 if form == "dense" else None
        self.v = None
        self.T = self.Tinv = None
        self.trend = np.zeros(self.n)
        self.t = None
        self._since_lin = 0
        self._di = np.diag_indices(self.n)
        self._rows_key = None
        self._patterns = {}
        self._since_sudden = self.settle
        self._gamma = 1.0
        # the initial prior not yet resolved: until the first step with nonlinear rows (a
        # scan) or whose PMU rows observe the network, when the layout has nonlinear rows
        self._unresolved = not self.is_linear.all()
        self._held = None
        # the held rows' noise (held_ratio 0): none where the dense form's projection holds
        # them where they are held; without it their linearization error walks at q_min
        self._held_q = 0.0 if self.project_held and self.form == "dense" else self.q_min
        if self.spec is not None and hold_constant:
            zi = np.isin(self.spec.bus, np.setdiff1d(net.zero_injection_buses,
                                                     self.injection_buses))
            self._held = np.flatnonzero(zi | (self.spec.kind == "vm2"))
            if self.adaptive:
                self.d[self._held] = self._held_q
            self._held_model = build_model(net, self.spec.subset(self._held))
        self._held_rows = np.zeros(0, dtype=np.int64) if self._held is None else \
            self._held.astype(np.int64)
        if self.trend_kf:
            k = self.n_noise
            self.v = np.zeros(k)
            self._vz = np.zeros(self.n)     # [v; 0] of the prediction
            if self._held is not None:    # the held rows have no slope
                pv[self._held] = 0.0
                self.ds[self._held] = self._ds_raw[self._held] = 0.0
            self.Py = np.diag(np.concatenate([np.full(self.n, self.p0), pv]))
        self._held_val = None
        self._one_row = False     # the last sudden change's raise was one row's
        # common_mode="load": the loads' pattern c (held rows 0) and the slope noise q_s
        self._c, self._q_s = None, 0.0
        if common_mode == "load":
            self._c = _load_pattern(net, self.spec)     # 0 on the held rows: no load there
            self._q_s = COMMON_FLOOR
        if self.linearization_tol is not None:   # s's stored forms, for _remainder_ratio
            self._spec_quad = self._spec_model.forms
        if form == "information":
            self._init_information()
        else:
            self._linearize(self.x)

    @property
    def common_noise(self) -> float:
        """The loads' common slope noise ``q_s`` (1 / s^3) of ``common_mode="load"`` (0
        without the option); settable to a positive finite number."""
        return self._q_s

    @common_noise.setter
    def common_noise(self, value):
        if self._c is None:
            raise ModelError(f"Tracker `common_noise` is the slope noise of "
                             f"common_mode='load'; got common_mode={self.common_mode!r}")
        self._q_s = _positive(value, "common_noise")

    # ------------------------------------------------------------------ helpers
    def _noise_rows(self, value, name):
        """One number for every noise row, or one per row (finite, non-negative)."""
        if isinstance(value, Real) and not isinstance(value, (bool, np.bool_)):
            if not (np.isfinite(value) and value >= 0):   # 0 as an array of zeros is
                raise ModelError(f"Tracker `{name}` must be a finite non-negative number; "
                                 f"got {value!r}")
            return np.full(self.n_noise, float(value))
        try:
            d = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ModelError(f"Tracker `{name}` must be None, a number or {self.n_noise} "
                             f"numbers; got {type(value).__name__}") from None
        if d.size != self.n_noise:
            raise ModelError(f"Tracker `{name}` must have {self.n_noise} finite "
                             f"non-negative entries (the noise rows of space="
                             f"{self.space!r}); got {d.size}")
        bad = np.flatnonzero(~(np.isfinite(d) & (d >= 0)))
        if bad.size:
            raise ModelError(f"Tracker `{name}` must have {self.n_noise} finite "
                             f"non-negative entries (the noise rows of space="
                             f"{self.space!r}); row {int(bad[0])} is {float(d[bad[0]])}")
        return d

    def _linearize(self, x):
        """``T = [J_s; d theta_slack]`` at ``x`` and the covariance carried into the new
        coordinates, ``P_y <- (T_new T_old^{-1}) P_y (T_new T_old^{-1})^T`` (voltage
        space: nothing to do)."""
        self._since_lin = 0
        if self.space == "voltage":
            return
        N, sl = self.N, self.net.slack_index
        Js = self._spec_model.jacobian(np.append(x, 1.0), dense=True)
        r = np.zeros(self.n)
        r[sl], r[N + sl] = -x[N + sl], x[sl]  # d(angle of the slack) times |V_s|^2
        T = np.vstack([Js, r])
        try:
            Tinv = np.linalg.inv(T)
        except np.linalg.LinAlgError:
            raise ModelError("Tracker: the power-flow specification Jacobian is singular at "
                             "the current state (a voltage collapsed?); expected a "
                             "power-flow-like state") from None
        A = T if self.Tinv is None else T @ self.Tinv
        n = self.n
        if self.linearization_tol is not None:
            self._x_lin = x.copy()
        if self.trend_kf:   # the slopes are rates of the same rows: only y moves
            P = self.Py = self.Py.copy()    # a step's result still holds the old one
            P[:n, :n] = A @ P[:n, :n] @ A.T
            P[:n, n:] = A @ P[:n, n:]
            P[n:, :n] = P[:n, n:].T
        else:
            self.Py = A @ self.Py @ A.T
        self.T, self.Tinv = T, Tinv
        self._rows_key = None   # the rows' J_y = J T^{-1} are recomputed at their next step

    def _to_y(self, J):
        return J if self.Tinv is None else J @ self.Tinv

    def _to_x(self, dy):
        return dy if self.Tinv is None else self.Tinv @ dy

    def _noise_diag(self, scale):
        """``scale * diag(d)`` padded to the n coordinates of y (the slack angle: none)."""
        q = np.zeros(self.n)
        q[:self.n_noise] = scale * self.d
        return q

    def _pattern(self, present):
        """The rows present at a step (cached by the pattern ``present``: the PMU frames
        between scans repeat one): their indices, whether they are all linear and any is a
        phasor, which are PMU rows (and whether all are), their ``sigma^2`` and which are
        squared magnitudes (read-only arrays)."""
        key = present.tobytes()
        pat = self._patterns.get(key)
        if pat is None:
            if len(self._patterns) >= 8:
                self._patterns.clear()
            rows = np.flatnonzero(present)
            lin = self.is_linear[rows]
            pmu = self.is_pmu[rows]
            pat = _Rows(key, rows, bool(lin.all()), bool(lin.any()), pmu, bool(pmu.all()),
                        self.sigma2[rows], rows[self._squared[rows]])
            for a in (pat.rows, pat.pmu, pat.s2, pat.squared):
                a.setflags(write=False)
            self._patterns[key] = pat
        return pat

    def _check_step(self, t, values, taken_at, truth):
        if type(t) is float:    # the common case, checked without the numbers ABC
            if not math.isfinite(t):
                raise ModelError(f"Tracker.step `t` must be a finite number of seconds; got "
                                 f"{t!r}")
        elif isinstance(t, (bool, np.bool_)) or not isinstance(t, Real) \
                or not math.isfinite(float_or_inf(t)):
            raise ModelError(f"Tracker.step `t` must be a finite number of seconds; got {t!r}")
        if self.t is not None and not t > self.t:
            raise ModelError(f"Tracker.step `t` must increase; got {t} after {self.t} (a "
                             f"scan that comes with a PMU frame goes in the frame's `values`, "
                             f"one step)")
        values = self.layout.aligned(values, "Tracker.step values")
        z = _real_array(values)
        if z is None:
            raise MeasurementError(f"Tracker.step `values` must be real numbers; got "
                                   f"{type(values).__name__}"
                                   + _kind_note(values))
        if np.asarray(values).dtype.kind == "b":  # True/False are no readings
            raise MeasurementError("Tracker.step `values` must be real numbers; got a bool "
                                   "array")
        if z.shape != (self.m,):  # a (1, m) or (2, m/2) array is not one snapshot's rows
            raise MeasurementError(f"Tracker.step `values` must have {self.m} entries in one "
                                   f"dimension, shape ({self.m},) (the layout, NaN for an "
                                   f"absent row); got shape {z.shape}")
        present, first_inf = _finite(z)
        if first_inf >= 0:
            raise MeasurementError(f"Tracker.step `values` has an infinite entry (row "
                                   f"{first_inf}); expected finite or NaN")
        pat = self._pattern(present)
        if pat.squared.size:    # the rows present that are squared magnitudes
            neg = pat.squared[z[pat.squared] < 0]
            if neg.size:
                raise MeasurementError(f"Tracker.step `values` row {int(neg[0])} "
                                       f"({self.layout.describe(int(neg[0]))}) is a squared "
                                       f"magnitude and must be >= 0; got {z[neg[0]]}")
        big = self._vparts[np.abs(z[self._vparts]) > VM_MAX]   # NaN (absent) is not
        if big.size:
            i = int(big[0])
            raise MeasurementError(f"Tracker.step `values` row {i} ({self.layout.describe(i)}) "
                                   f"is a voltage phasor part of {z[i]} p.u., above {VM_MAX:g} "
                                   f"p.u.: is the unit right (kV read as p.u.)?")
        if not pat.has_phasor:
            raise MeasurementError("Tracker.step needs at least one PMU phasor value per step "
                                   "(the angle reference); got none (a scan without PMU "
                                   "values goes with the next PMU frame, aged by `taken_at`)")
        if taken_at is None:
            tau = None
        else:
            ta_given = self.layout.aligned(taken_at, "Tracker.step taken_at")
            ta = _real_array(ta_given)
            if ta is None:
                raise MeasurementError(f"Tracker.step `taken_at` must be real time stamps; got "
                                       f"{type(taken_at).__name__}" + _kind_note(taken_at))
            if np.asarray(ta_given).dtype.kind == "b":  # True/False are no time stamps
                raise MeasurementError("Tracker.step `taken_at` must be real time stamps; got "
                                       "True/False (a mask of the aged rows is no time stamp)")
            try:
                ta = np.broadcast_to(ta, (self.m,))
            except ValueError:
                raise MeasurementError(f"Tracker.step `taken_at` must be one time stamp or "
                                       f"{self.m}; got {np.shape(ta)}") from None
            # "not after t" up to the rounding of a stamp computed another way: at Unix
            # times (1.7e9 s, ulp 2.4e-7 s) t0 + k/60 and pandas' stamp of the same instant
            # differed by up to 2 ulps, and 1e-12 s refused a third of a 60 Hz stream
            late = np.flatnonzero(present & ~(np.isfinite(ta) & (
                ta <= t + max(1e-12, 16.0 * float(np.spacing(abs(t)))))))
            if late.size:
                i = int(late[0])
                more = f" (and {late.size - 1} more)" if late.size > 1 else ""
                raise MeasurementError(f"Tracker.step `taken_at` must be finite time stamps "
                                       f"not after t={t}; row {i} "
                                       f"({self.layout.describe(i)}) has {ta[i]}{more}")
            tau = np.maximum(np.where(present, t - ta, 0.0), 0.0)
            if not tau.any():
                tau = None
        if truth is not None:
            try:
                truth = np.asarray(truth)
                if np.iscomplexobj(truth):
                    truth = np.concatenate([truth.real, truth.imag])
                truth = None if truth.dtype.kind in "USV" else truth.astype(float)
            except (TypeError, ValueError, OverflowError):
                truth = None
            if truth is None:
                raise ModelError("Tracker.step `truth` must be numbers")
            if truth.shape != (self.n,):
                raise ModelError(f"Tracker.step `truth` must be N complex voltages or a 2N "
                                 f"state; got shape {np.shape(truth)}")
            _check_finite_state(truth, self.net, "Tracker.step `truth`")
        return float(t), z, present, pat, tau, truth

    def _resolves(self, rows, linear) -> bool:
        """Whether this step resolves the initial prior (``_unresolved`` until then): its
        rows are nonlinear (a scan), or linear rows whose (constant) Jacobian has structural
        rank 2N (the PMUs alone observe the network)."""
        if not self._unresolved:
            return False
        if not linear:
            return True
        J = self._L[rows] if self._L is not None else self._J[rows]
        return bool(structural_rank(sp.csr_matrix(J)) == self.n)

    def _eval(self, x, rows, linear):
        if linear:
            J = self._L[rows]
            return J @ x + self._h0[rows], J
        zz = np.append(x, 1.0)
        return self.model.evaluate(zz)[rows], self.model.jacobian(zz, dense=True)[rows]

    # ------------------------------------------------------------------ the step
    def run(self, series, *, progress: bool = False):
        """Track a whole :class:`~pmuse_opt.measurement_files.MeterSeries`
        (:func:`~pmuse_opt.read_series`, :func:`~pmuse_opt.read_wide` of a stream: PMU
        rows at every time stamp, SCADA rows at the scans): one :meth:`step` per time stamp,
        each reading aged by its own stamp (``series.taken``, :func:`read_series`'
        ``period``/``align="ceil"`` puts a scan on the next frame), into the
        :class:`~pmuse_opt.estimator.SeriesResult` that ``to_frame``, ``branch_frame``
        and :func:`~pmuse_opt.plot_series` take: ``V`` the posterior voltages, ``success``
        and ``nit`` each step's ``converged`` and ``iterations``, ``removed`` the rows it
        flagged as bad data (``TrackStep.flagged``), ``missing`` the rows absent; ``cost``,
        ``chi2`` and the standard deviations are not defined (NaN, None).  The sigmas are
        the tracker's layout's (the series' per reading sigmas are not used).

        Raises
        ------
        MeasurementError
            ``series`` not a MeterSeries of this tracker's layout (the same meters in the
            same order), or what :meth:`step` refuses at a time stamp (a time stamp without
            a PMU phasor), naming it.
        """
        from tqdm.auto import tqdm

        if not isinstance(series, MeterSeries):
            raise MeasurementError(f"Tracker.run `series` must be a MeterSeries (read_series, "
                                   f"read_wide); got {type(series).__name__}")
        k = self.layout.label_view().first_difference(series.layout)
        if k is not None:
            raise MeasurementError(
                f"Tracker.run: the series' layout is not the tracker's "
                + (f"({len(series.layout)} meters, the tracker's {len(self.layout)})"
                   if len(series.layout) != len(self.layout) else
                   f"(row {k} is {series.layout.describe(k)}, the tracker's "
                   f"{self.layout.describe(k)})")
                + ": build the tracker on `series.layout`")
        if not isinstance(progress, (bool, np.bool_)):
            raise MeasurementError(f"Tracker.run `progress` must be True or False; got "
                                   f"{progress!r:.60}")
        T, N = len(series), self.net.n_bus
        V = np.empty((T, N), dtype=complex)
        ok, nit, secs = np.zeros(T, bool), np.zeros(T, np.int64), np.zeros(T)
        removed = []
        with tqdm(total=T, desc="track", unit="step", disable=not progress) as bar:
            for j in range(T):
                t0 = time.perf_counter()
                taken = None if series.taken is None else series.taken[j]
                try:
                    st = self.step(float(series.times[j]), series.values[j], taken_at=taken)
                except MeasurementError as exc:
                    raise MeasurementError(f"Tracker.run at time stamp {j} (t = "
                                           f"{time_text(series.times[j])} s): {exc}") from None
                V[j], ok[j], nit[j] = st.V, st.converged, st.iterations
                removed.append(np.flatnonzero(st.flagged))
                secs[j] = time.perf_counter() - t0
                bar.update(1)
        return SeriesResult(V=V, success=ok, status=np.where(ok, 1, 0).astype(np.int64),
                            nit=nit, cost=np.full(T, np.nan), seconds=secs,
                            bus_ids=self.net.bus_ids.copy(),
                            missing=np.isnan(series.values).sum(axis=1).astype(np.int64),
                            chi2=np.full(T, np.nan), dof=np.zeros(T, np.int64),
                            unobserved=np.zeros(T, np.int64), removed=tuple(removed))

    def step(self, t, values, *, taken_at=None, alarm=False, truth=None) -> TrackStep:
        """Predict to ``t`` and update with the rows of ``values`` that are not NaN.

        Parameters
        ----------
        t : float
            Time of the step (s), increasing.
        values : array_like, (len(layout),)
            Measured values in layout order; NaN marks a row absent at this step.  A PMU
            whose voltage phasor reads below :data:`DROPOUT_VM` p.u. (a dropout filled
            with zeros) is absent: its phasor rows (the voltage and the currents metered at
            its bus) are left out and ``flagged``.
        taken_at : float or array_like, optional
            Time stamp of each value (default ``t``); older values are aged (module
            docstring).
        alarm : bool
            The monitor's alarm at this step (inflates the process noise).
        truth : array_like, optional
            True voltages (N complex) or state (2N) for :attr:`TrackStep.nees`.

        Raises
        ------
        ModelError
            ``t`` not a finite real number or not after the previous step's, ``truth`` not
            N voltages or 2N finite numbers, or a numerical failure of the update.
        MeasurementError
            ``values`` not ``len(layout)`` real numbers (NaN for an absent row; no
            infinity) with at least one PMU phasor that is not a dropout, a ``v_re`` or
            ``v_im`` value above ``VM_MAX`` (3) p.u. in magnitude (a unit error), or
            ``taken_at`` not real time stamps (one, or one per row) none after ``t``; all
            checked before any work.
        """
        if alarm is not False and alarm is not True and not isinstance(alarm, np.bool_):
            raise ModelError(f"Tracker.step `alarm` must be True or False; got {alarm!r:.60}")
        t, z, present, pat, tau, truth = self._check_step(t, values, taken_at, truth)
        alarm = bool(alarm)
        dropped = self._dropout_rows(z, present, t)
        if dropped is not None:
            z, present = np.where(dropped, np.nan, z), present & ~dropped
            pat = self._pattern(present)
        res = self._steps(t, z, present, pat, tau, alarm, truth)
        if dropped is not None:
            res.flagged[dropped] = True
        return res

    def _dropout_rows(self, z, present, t):
        """The phasor rows of the PMUs whose voltage phasor reads below
        :data:`DROPOUT_VM` p.u. in this frame (a dropout filled with zeros: no bus of a
        network in service is at that voltage), or None.  They are left out, and flagged."""
        re_row, im_row, rows_of = self._dropouts
        if re_row.size == 0:
            return None
        ok = present[re_row] & present[im_row]
        low = ok & (np.hypot(z[re_row], z[im_row]) < DROPOUT_VM)
        if not low.any():
            return None
        out = np.zeros(self.m, dtype=bool)
        for g in np.flatnonzero(low):
            out[rows_of[g]] = True
        if not (present & ~out & self.is_linear).any():
            raise MeasurementError(f"Tracker.step at t={t}: every PMU voltage phasor present "
                                   f"reads below {DROPOUT_VM} p.u. (a dropout filled with "
                                   f"zeros?); mark missing values NaN")
        return out

    def _steps(self, t, z, present, pat, tau, alarm, truth) -> TrackStep:
        """The step, with the rows a scan cannot keep left out (see :meth:`step`)."""
        if pat.linear:      # a PMU frame: a Kalman update, nothing to converge
            return self._one_step(t, z, present, pat, tau, alarm, truth)
        saved = self._saved_state()
        out = np.zeros(self.m, dtype=bool)      # rows left out of the scan
        converged = True
        try:
            try:
                return self._one_step(t, z, present, pat, tau, alarm, truth)
            except _LeaveOut as leave:
                # a gross error in a scan's row: the step taken again without it
                self.__dict__.update(saved)
                out[leave.rows] = True
                z, present = np.where(out, np.nan, z), present & ~out
                res = self._one_step(t, z, present, self._pattern(present), tau, alarm,
                                     truth)
        except _NotConverged:
            # the scan's rows do not fit the prediction (a unit error, a wrong sign): the
            # step is taken again from the same state with its PMU rows only, and the
            # scan's rows are reported as left out
            self.__dict__.update(saved)
            scan = present & ~self.is_linear
            out |= scan
            z, present = np.where(scan, np.nan, z), present & ~scan
            res = self._one_step(t, z, present, self._pattern(present), tau, alarm, truth)
            converged = False
        res.flagged[out] = True
        object.__setattr__(res, "converged", converged)   # the frozen result, built here
        return res

    def _screen_scan(self, nu, sqS, pmu, rows):
        """A scan's rows other than PMU phasors, screened at the prediction: at most
        ``max_flagged`` of them with ``|nu_i| / sqrt(S_i)`` over ``threshold`` are gross
        errors, left out by :meth:`step` (:class:`_LeaveOut`); more than that, the scan
        says the state moved, and they stay.  ``nu_i`` and ``S_i`` are the row's own (at
        the prediction, before any row is fitted), so one bad value does not show in the
        others."""
        over = np.flatnonzero(~pmu & (np.abs(nu) > self.threshold * sqS))
        if 0 < over.size <= self.max_flagged:
            raise _LeaveOut(rows[over])

    def _saved_state(self) -> dict:
        """The attributes, arrays and containers copied, to roll a step back (0.1 ms on
        case30, 0.9 ms on case2869pegase's information form: a scan's cost is far more)."""
        return {key: value.copy() if isinstance(value, (np.ndarray, list, dict, set))
                else value for key, value in self.__dict__.items()}

    def _one_step(self, t, z, present, pat, tau, alarm, truth) -> TrackStep:
        """One step of the form (arguments checked)."""
        if self.form == "information":
            return self._step_information(t, z, present, tau, alarm, truth)
        dt = 0.0 if self.t is None else t - self.t
        rows, linear, pmu = pat.rows, pat.linear, pat.pmu
        k, n = self.n_noise, self.n
        resolving = self._resolves(rows, linear)
        # ---- prediction (diagonal in y: the noise rows are coordinates of y)
        x_pred = self.x + self.trend * dt if self.transition == "holt" else self.x
        fac = self.alarm_inflation if alarm else 1.0
        # Py_pred is this step's own array from here: updated in place below; base is
        # diag(F P F^T), the identification's reference; on the diagonal
        # += fac dt diag(d, 0) (and fac dt diag(d_v) on the slopes)
        if self.trend_kf and dt > 0:
            # (y, v) <- F (y, v), F = [[I, dt E], [0, I]]: x moves along M v dt
            if self.Tinv is None:
                vz = self._vz      # [v; 0]
                vz[:k] = self.v
                x_pred = self.x + vz * dt
            else:
                x_pred = _trend_state(self.x, self.Tinv, self.v, dt)
            # the loads' common slope (common_mode="load"): + fac dt q_s c c^T on the
            # slopes; base takes its diagonal, so that the slopes' own rows d_v are
            # identified apart from it
            Py_pred, base = _trend_predict(self.Py, n, k, dt, fac * dt, self.d, self.ds,
                                           _NO_ROWS if self._c is None else self._c,
                                           fac * dt * self._q_s)
        elif dt > 0:
            Py_pred, base = _walk_predict(self.Py, fac * dt, self.d)
        else:   # the first step: no prediction, nothing identified (base unused)
            Py_pred, base = self.Py.copy(), None
        # ---- innovations at the prediction
        if linear:
            if self._rows_key != pat.key:   # the rows of the last linear step, cached
                self._rows_key = pat.key
                self._rows_L, self._rows_h0 = self._L[rows], self._h0[rows]
                if not self._rows_h0.any():  # phasors: h = L x
                    self._rows_h0 = None
                self._rows_Ly = self._to_y(self._rows_L)
                # common_mode="load": the rows' signature g = J_y c of the common move
                self._rows_gc = None if self._c is None else \
                    self._rows_Ly[:, :k] @ self._c
            h = self._rows_L @ x_pred
            if self._rows_h0 is not None:
                h += self._rows_h0
            J = None
            Jy = self._rows_Ly
        else:
            zz = np.append(x_pred, 1.0)
            h = self.model.evaluate(zz)[rows]
            J = self.model.jacobian(zz, dense=True)[rows]
            Jy = self._to_y(J)
        s2 = pat.s2
        if tau is None:
            nu = z[rows] - h
        else:
            corr = np.zeros(rows.size)
            s2 = s2 + tau[rows] * ((Jy[:, :k] ** 2) @ self.d)
            if self.transition == "holt":
                corr = -tau[rows] * ((self._L[rows] if J is None else J) @ self.trend)
            elif self.trend_kf:
                # an aged value is of y - tau E v (+ the noise over tau): the slopes are in
                # its Jacobian, -tau J M, and its mean moved by -tau J M v
                G = Jy[:, :k]
                ta = tau[rows]
                corr = -ta * (G @ self.v)
                s2 = s2 + ta ** 3 / 3 * ((G ** 2) @ self.ds)
                if self._c is not None:
                    s2 = s2 + ta ** 3 / 3 * self.common_noise * (G @ self._c) ** 2
                Jy = np.hstack([Jy, -ta[:, None] * G])
            nu = z[rows] - h - corr
        inno = self._innovations(Jy, Py_pred, s2, nu)
        # several PMU rows far off at once: a change of state; else the largest whitened
        # residual over the threshold is a gross error unless one noise row's step
        # explains the innovations better
        sqS = inno["sqS"]
        # the PMU rows over the threshold, and the largest whitened residual's row
        n_over, worst, r_worst = _screen(nu, sqS, inno["r"], pmu, self.threshold)
        sudden = n_over > self.max_flagged
        if not linear and dt > 0 and not sudden:
            # (as the information form: when the PMU rows say the state moved, a scan's
            # rows far from the prediction are its evidence, not gross errors)
            self._screen_scan(nu, sqS, pmu, rows)
        if not sudden and dt > 0:   # the first step has no prediction to be off from
            if r_worst > self.threshold:
                # just after a change of state the evidence for bad data must be stronger
                settling = self._since_sudden < self.settle
                if (settling and r_worst <= SETTLE_FACTOR * self.threshold) \
                        or self._change_explains_better(Jy, inno, pmu):
                    sudden, worst = True, -1
            else:
                worst = -1
        else:
            worst = -1
        flagged = np.zeros(rows.size, dtype=bool)
        raise_by = 0.0
        bad = -1
        dv = None     # the slopes' correction when it is not dy's (_change_remainder)
        if sudden and dt > 0:
            Py_pred, inno, raise_by, bad = self._raise_for_change(Jy, Py_pred, s2, nu, pmu,
                                                                   inno, dt)
            sqS = inno["sqS"]
            if bad >= 0:
                flagged[bad] = True
        elif worst >= 0:
            flagged[worst] = True
        nin = nu / sqS
        any_flagged = bad >= 0 or worst >= 0
        use = ~flagged
        scale = self.scan_matching == "scale" and not linear
        pred_diag = Py_pred.diagonal().copy() if scale else None
        # ---- update
        if linear:
            if any_flagged:
                inno = self._innovations(Jy[use], Py_pred, s2[use], nu[use])
            if self._c is not None and dt > 0 and not sudden and not self._unresolved:
                if any_flagged:
                    self._identify_common(Jy[use], inno)
                else:   # the rows' signature J_y c, cached with their J_y
                    self._identify_common(Jy, inno, self._rows_gc)
            # S = C C^T: dy = (C^{-1} J P)^T C^{-1} nu, P_y = P_pred - (C^{-1} J P)^T (C^{-1} J P)
            # W = C^{-1} J P in Fortran order: contiguous for dsyrk below
            Wp = np.matmul(inno["Ci"], inno["JyP"], out=np.empty(inno["JyP"].shape, order="F"))
            dy = Wp.T @ inno["w"]
            # P_y = P_pred - W^T W: BLAS dsyrk on the upper triangle, in place on this
            # step's own P_pred (or _raise_for_change's; Py.T is its memory in Fortran
            # order, whose lower triangle is the upper one; the returned array is the
            # result either way), then mirrored
            Py = dsyrk(-1.0, Wp, beta=1.0, c=Py_pred.T, trans=1, lower=1, overwrite_c=1).T
            _mirror_upper(Py)
            x = x_pred + self._to_x(dy[:n])
            nit = 1
            if sudden and dt > 0 and self._one_row and self.spec is not None:
                # the step's second-order term out of the rows its prior holds (module
                # docstring, "Held rows"); the identification keeps the linear dy
                x_lin = x
                x, dv = self._change_remainder(x_pred, x, dy, Wp, inno["Ci"],
                                               Jy[use] if any_flagged else Jy)
                if self._held_val is not None:   # not a linear change of the held rows
                    self._held_from = self._held_from + (x - x_lin)
        elif self.trend_kf and tau is not None:
            # an aged value in a scan sees the slopes: Gauss-Newton on the joint (y, v)
            x, dy, Py, nit = self._iterate_joint(x_pred, Py_pred, z, rows[use],
                                                 tau[rows][use], s2[use])
            Py = 0.5 * (Py + Py.T)
        elif self.trend_kf:
            # Gauss-Newton on the marginal of y; the slopes by conditioning on it
            Pyy = Py_pred[:n, :n]
            x, dy, Pp, nit = self._iterate(t, x_pred, Pyy, z, rows[use],
                                           0.0 if tau is None else corr[use], s2[use])
            Kv = np.linalg.solve(Pyy, Py_pred[:n, n:]).T
            dy = np.concatenate([dy, Kv @ dy])
            Py = np.empty_like(Py_pred)
            Py[:n, :n] = Pp
            Py[n:, :n] = Kv @ Pp
            Py[:n, n:] = Py[n:, :n].T
            Py[n:, n:] = Py_pred[n:, n:] - Kv @ (Pyy - Pp) @ Kv.T
            Py = 0.5 * (Py + Py.T)
        else:
            x, dy, Py, nit = self._iterate(t, x_pred, Py_pred, z, rows[use],
                                           0.0 if tau is None else corr[use], s2[use])
            Py = 0.5 * (Py + Py.T)
        if self.trend_kf:
            self.v = self.v + (dy[n:] if dv is None else dv)
        split = self.noise_split != "none" and linear and dt > 0 and not sudden
        if split:
            self._e_age += 1
            if self._e_age >= SPLIT_EVERY:
                self._e = self._shares(Jy[use] if any_flagged else Jy, inno, fac * dt)
                self._e_age = 0
        relinearize = (not linear or self._since_lin + 1 >= RELINEARIZE_EVERY
                       or (self.relinearize_settle and (sudden or self._since_sudden
                                                        < self.settle)))
        if not relinearize and self.linearization_tol is not None:
            relinearize = self._remainder_large(x, Py)
        # the held rows' belief starts at the first estimate that resolved the initial prior
        x_upd, x = x, x if self._unresolved and not resolving else \
            self._project_held(x, relinearize)
        # ---- on-line process noise: covariance matching of the corrections, in y (not
        # while the corrections resolve the initial prior: they are of p0, not of d)
        if dt > 0 and not self._unresolved:
            # Myers-Tapley's estimates smoothed (no sudden change, no scan's scale rule):
            # one compiled pass per set of rows (_match_rows)
            additive = not scale and not sudden
            if not additive:
                dP = Py.diagonal() - base
            if scale:
                # the scale of the variance the scan removed: d_i dy_i^2 / Delta_i
                dl = pred_diag - Py.diagonal()
                ok = dl > 0
                ratio = np.where(ok, dy ** 2 / np.where(ok, dl, 1.0), 1.0)
            if self.adaptive:
                nin_clean = nin[pmu & use] if any_flagged else nin if pat.all_pmu else nin[pmu]
                if additive:
                    self._identify_additive(Py, base, dy, dt, nin_clean,
                                            self._e if split else None)
                else:
                    self._identify(self.d * ratio[:k] if scale else (dy[:k] ** 2 + dP[:k]) / dt,
                                   sudden, nin_clean)
            if self.slope_adaptive and not sudden:
                a = self.adapt_rate
                if additive:
                    self._ds_raw, self.ds = _match_rows(self._ds_raw, a, self._gamma,
                                                        self.q_min, self._held_rows, 0.0, Py,
                                                        base, dy, dt, n, *self._no_split)
                else:
                    self._ds_raw = (1 - a) * self._ds_raw + a * (self.ds * ratio[n:])   # scale
                    self.ds = np.maximum(self._gamma * self._ds_raw, self.q_min)
                    if self._held is not None:
                        self.ds[self._held] = 0.0
        nees = float("nan")
        Pyy = Py[:n, :n]
        if truth is not None:
            ey = (x - truth) if self.T is None else self.T @ (x - truth)
            nees = float(ey @ np.linalg.solve(Pyy, ey))
        if self.transition == "holt" and dt > 0 and linear:
            self.trend = self.beta * (x_upd - self.x) / dt + (1 - self.beta) * self.trend
        self.x, self.Py, self.t = x, Py, t
        self._unresolved = self._unresolved and not resolving
        self._since_sudden = 0 if sudden else self._since_sudden + 1
        Tinv = self.Tinv
        self._since_lin += 1
        if relinearize:
            self._linearize(x)
        return self._result(t, x, rows, nu, nin, flagged, sudden, alarm, fac + raise_by, nees,
                            nit, _factors=(Pyy, Tinv))

    def _change_remainder(self, x_pred, x, dy, Wp, Ci, Jy):
        r"""The update of a PMU frame with an accepted one-row sudden change redone with
        the step's nonlinear remainder (module docstring, "Held rows"): the prior's mean
        in ``y`` shifted by ``-rho``, ``rho = s(x_1) - s(x_pred) - T_s (x_1 - x_pred)`` at
        the linear update ``x_1``, and the Kalman update of the same ``K`` (one
        Gauss–Newton correction with ``T`` kept, the covariance the linear update's):

        .. math::

            a = a_{pred} + K \nu - (I - K H) [\rho; 0], \qquad
            K = P_{pred} H^T S^{-1} = W^T C^{-1}

        (``a`` = ``(y, v)``, ``H`` = ``Jy``, ``W = C^{-1} H P_pred``, ``S = C C^T``).
        Returns the corrected state ``x`` and the correction of the slopes (None without
        the trend)."""
        k, n = self.n_noise, self.n
        sm = self._spec_model
        full = np.zeros(dy.size)
        full[:k] = (sm.evaluate(np.append(x, 1.0)) - sm.evaluate(np.append(x_pred, 1.0))
                    - self.T[:k] @ (x - x_pred))
        da = dy - full + Wp.T @ (Ci @ (Jy @ full[:Jy.shape[1]]))
        return x_pred + self._to_x(da[:n]), (da[n:] if self.trend_kf else None)

    def _remainder_large(self, x, Py):
        r"""Whether the linearization error since the last linearization at ``x_l``,
        ``e = s(x) - s(x_l) - T_s (x - x_l)`` (exact: ``s`` is quadratic in the Cartesian
        voltages, so ``e`` is its quadratic part at ``x - x_l``, :func:`_remainder_ratio`),
        is large against the posterior variances of ``y``:
        ``sum_i e_i^2 / P_{y,ii} > linearization_tol`` (module docstring, "Held rows")."""
        return bool(_remainder_ratio(*self._spec_quad, x, self._x_lin, Py)
                    > self.linearization_tol)

    def _project_held(self, x, now):
        """Hold the held rows where the filter believes them (module docstring, "Held
        rows").  ``T`` is fixed between relinearizations, so the steps' linear changes
        ``T_H (x_k - x_{k-1})`` since the last one sum to ``T_H (x - x_last)``; when ``now``
        (a step followed by a relinearization; the PMU frames between pay nothing) the
        belief ``b_H`` takes that sum and one Newton step along the held coordinates of
        ``y`` puts ``s_H(x)`` at ``b_H``."""
        if self._held is None or self.Tinv is None or not self.project_held:
            return x
        if self._held_val is None:
            self._held_val = self._held_model.evaluate(np.append(x, 1.0))
            self._held_from = x
            return x
        if not now:
            return x
        self._held_val = self._held_val + self.T[self._held] @ (x - self._held_from)
        x = x - self.Tinv[:, self._held] @ (self._held_model.evaluate(np.append(x, 1.0))
                                            - self._held_val)
        self._held_from = x
        return x

    def _result(self, t, x, rows, nu, nin, flagged, sudden, alarm, factor, nees, nit,
                **extra) -> TrackStep:
        """The :class:`TrackStep` of a step: the rows' innovations spread over the layout
        (NaN where absent), the process noise times the step's ``factor``."""
        inn, ninn, flg, V, state = _spread(self.m, rows, nu, nin, flagged, x)
        return TrackStep(t=t, V=V, state=state, innovation=inn,
                         normalized_innovation=ninn, flagged=flg, sudden_change=bool(sudden),
                         alarm=alarm, process_noise=float(np.add.reduce(self.d) / self.n_noise
                                                          * factor),
                         nees=nees, iterations=nit, **extra)

    def _shares(self, Jy, inno, ddt):
        r"""The rows' shares ``e_i = g_i^T S^{-1} g_i / (c_i / (1 + ddt d_i c_i))`` in
        [0, 1] of what a PMU frame tells about their own steps (module docstring,
        ``noise_split``): ``c_i = g_i^T S_0^{-1} g_i``, ``S_0 = S - G diag(ddt d) G^T``,
        ``G`` the noise rows' columns of ``J_y``; 1 for a row the frame does not see, and
        every row's (None) if ``S_0`` is not positive definite."""
        G = Jy[:, :self.n_noise]
        Dd = ddt * self.d
        C0, info = dpotrf(inno["Sm"] - (G * Dd) @ G.T, lower=1, clean=1)
        if info:
            return None
        X, info = dtrtrs(C0, G, lower=1)
        if info:
            return None
        c = np.einsum("ij,ij->j", X, X)
        CG = inno["Ci"] @ G
        b = np.einsum("ij,ij->j", CG, CG)
        own = c / (1.0 + Dd * c)
        ok = own > 1e-12 * max(own.max(), 1e-300)
        return np.clip(np.where(ok, b / np.where(ok, own, 1.0), 1.0), 0.0, 1.0)

    def _identify(self, num, sudden, nin_clean):
        """The on-line noise rows from this step's estimates ``num`` of ``d`` (module
        docstring): smoothed (the rows that moved take a sudden change's level at once),
        their level pulled by the clean PMU rows' normalised innovations, the held rows at 0
        or ``q_min`` (``hold_constant``), or ``held_ratio``'s level."""
        if sudden:
            self._d_raw = np.maximum(self._d_raw, num)
        else:
            a = self.adapt_rate
            self._d_raw = (1 - a) * self._d_raw + a * num
        if not sudden and self.innovation_rate > 0 and nin_clean.size:
            # level of d: the PMU innovations' mean square pulled to 1
            r = np.add.reduce(nin_clean ** 2) / nin_clean.size   # np.mean's sum, faster
            self._gamma *= np.exp(self.innovation_rate * (r - 1.0))
        self.d = np.maximum(self._gamma * self._d_raw, self.q_min)
        if self._held is not None:
            self.d[self._held] = self._held_q if self.held_ratio == 0 else \
                max(self.q_min, self.held_ratio * self.d.max())

    def _identify_common(self, Jy, inno, g=None):
        r"""The loads' common slope noise ``q_s`` from a PMU frame (``common_mode="load"``):
        ``g = J_y c`` is the frame's signature of every load moving along ``c``, and
        ``u = (g^T S^{-1} \nu)^2 / (g^T S^{-1} g)`` its normalised innovation square
        (chi-square(1) for a consistent filter; the derivative of the frame's
        log-likelihood along ``S + beta g g^T`` is ``(g^T S^{-1} g)(u - 1) / 2``).  ``q_s``
        follows a constant-gain stochastic-approximation step in ``log q_s``,

        .. math::

            \log q_s \leftarrow \log q_s + a\,(\min(u, u_{cap}) - u_0), \qquad
            q_s \ge q_{floor},

        ``a`` the ``adapt_rate``, ``u_0`` :data:`COMMON_TARGET`, ``u_cap``
        :data:`COMMON_CAP`, ``q_floor`` :data:`COMMON_FLOOR`: the common slope is raised
        only while the frames' innovation along the loads' common move has a mean square
        above ``u_0`` times its model variance, and falls back to its floor otherwise.
        ``g`` is computed from ``Jy`` unless given (the cached ``J_y c`` of the rows)."""
        Cg = inno["Ci"] @ (Jy[:, :self.n_noise] @ self._c if g is None else g)
        b = Cg @ Cg
        if not b > 0:      # the frame does not see the common mode
            return
        u = (Cg @ inno["w"]) ** 2 / b
        q = self.common_noise * math.exp(self.adapt_rate * (min(u, COMMON_CAP)
                                                            - COMMON_TARGET))
        self._q_s = max(q, COMMON_FLOOR)

    def _identify_additive(self, Py, base, dy, dt, nin_clean, e=None):
        r""":meth:`_identify` (no sudden change) for Myers–Tapley's estimates
        ``(dy_i^2 + P_{y,ii} - base_i) / dt`` of a step (``base`` the diagonal of the
        propagated prior ``F P F^T``): the level ``gamma`` first (it does not depend on
        the rows), then the rows smoothed and floored in one pass (:func:`_match_rows`,
        with the rows' shares ``e`` of ``noise_split`` if given)."""
        if self.innovation_rate > 0 and nin_clean.size:
            r = np.add.reduce(nin_clean ** 2) / nin_clean.size   # np.mean's sum, faster
            self._gamma *= np.exp(self.innovation_rate * (r - 1.0))
        at_floor = self.held_ratio == 0    # the held rows at _held_q
        held = self._held_rows if at_floor else self._held_rows[:0]
        e, r0 = self._no_split if e is None else (e, self._r0)
        self._d_raw, self.d = _match_rows(self._d_raw, self.adapt_rate, self._gamma,
                                          self.q_min, held, self._held_q, Py, base, dy, dt, 0,
                                          e, r0)
        if not at_floor and self._held is not None:
            self.d[self._held] = max(self.q_min, self.held_ratio * self.d.max())

    def _innovations(self, Jy, Py_pred, s2, nu):
        """``S = J_y P_pred J_y^T + diag(s^2)`` of the rows, its Cholesky factor's inverse
        ``C^{-1}`` (``S = C C^T``), ``w = C^{-1} nu``, ``u = S^{-1} nu``, the whitened
        normalised residuals ``r_i = u_i / sqrt((S^{-1})_ii)`` (standard normal for clean
        data), and ``S_ii`` with its square root (``w``, ``u`` and ``r`` in one pass,
        :func:`_whiten`)."""
        # transition="trend": J_y may stop before the slopes' columns (rows that do not
        # see them); J_y P_pred then takes the first rows of P_pred only
        c = Jy.shape[1]
        JyP = Jy @ Py_pred[:c]
        S = JyP[:, :c] @ Jy.T
        dS = _diag_view(S)
        dS += s2     # in place on S's diagonal
        C, info = dpotrf(S, lower=1, clean=1)    # the upper triangle zeroed
        if info:
            raise ModelError("Tracker.step: the innovation covariance is not positive "
                             "definite") from None
        Ci, info = dtrtri(C, lower=1)    # the inverse of a lower factor keeps C's zeros
        w, u, r, Sd, sqS = _whiten(Ci, nu, S)
        return {"JyP": JyP, "S": Sd, "sqS": sqS, "Sm": S, "Ci": Ci, "w": w, "u": u, "r": r}

    def _raise_for_change(self, Jy, Py_pred, s2, nu, pmu, inno, dt):
        """The process noise of a step with a sudden change (module docstring, "Innovations,
        bad data, process noise"): where a step of one noise row explains the innovations,
        sized by covariance matching, both without the PMU row ``i_0`` of the largest
        whitened residual.  If that explains every other PMU row (none left over the
        threshold), ``i_0`` is bad data when its whitened residual still exceeds
        ``SETTLE_FACTOR`` times the threshold (the others judged without ``i_0``'s value).
        If it does not, the same is tried once without the PMU row ``i_1`` of the best pair
        "a gross error in ``i_1`` and a step of one noise row" (:meth:`_joint_candidate`; a
        change whose whitened signature exceeds the gross error's puts ``i_0`` on a clean
        row).  Otherwise the change is not one row's and the noise is raised in the shape
        of ``d`` over all rows.  Returns the raised ``P_y,pred``, its innovations, the
        raise relative to ``dt d`` and the flagged row or -1."""
        k = self.n_noise
        self._one_row = False
        cand = int(np.argmax(np.where(pmu, np.abs(inno["r"]), 0.0)))
        out = self._raise_one_row(Jy, Py_pred, s2, nu, pmu, dt, cand)
        if out is None:
            alt = self._joint_candidate(Jy, inno, pmu)
            if alt >= 0 and alt != cand:
                out = self._raise_one_row(Jy, Py_pred, s2, nu, pmu, dt, alt)
        if out is not None:
            return out
        g = dt * ((Jy[pmu, :k] ** 2) @ self.d)
        f = max(np.sum(nu[pmu] ** 2 - inno["S"][pmu]) / max(np.sum(g), 1e-300), 0.0)
        P0 = Py_pred.copy()
        P0[self._di] += self._noise_diag(f * dt)
        return P0, self._innovations(Jy, P0, s2, nu), f, -1

    def _raise_one_row(self, Jy, Py_pred, s2, nu, pmu, dt, cand):
        """The one-row raise of :meth:`_raise_for_change` without the PMU row ``cand``:
        ``(P_1, innovations, raise relative to dt d, cand or -1)`` when no other PMU row
        is left over the threshold against the raised ``S`` (their whitened residuals
        without row ``cand``), else None; ``cand`` is flagged when its whitened residual
        against the raised ``S`` (every row) exceeds ``SETTLE_FACTOR`` times the
        threshold."""
        k = self.n_noise
        keep = np.arange(nu.size) != cand
        if not keep.any():     # the candidate alone: no other row to place a step with
            return None
        ik = self._innovations(Jy[keep], Py_pred, s2[keep], nu[keep])
        a, b, ok = self._one_row_steps(Jy[keep], ik)
        if not ok.any():
            return None
        w = _one_row_weights(a, b, ok)
        pk = pmu[keep]
        excess = np.sum(nu[keep][pk] ** 2 - ik["S"][pk])
        q = max(excess, 0.0) / max(np.sum((Jy[keep][pk, :k] ** 2) @ w), 1e-300) * w
        P1 = Py_pred.copy()
        P1[self._di[0][:k], self._di[1][:k]] += q
        # the other rows are judged without the candidate's value: a gross error there
        # leaks into their whitened residuals through S^{-1} (case14: 0.28 of it)
        iw = self._innovations(Jy[keep], P1, s2[keep], nu[keep])
        if not np.all(np.abs(iw["r"][pk]) <= self.threshold):
            return None
        i1 = self._innovations(Jy, P1, s2, nu)
        self._one_row = True
        bad = cand if abs(i1["r"][cand]) > SETTLE_FACTOR * self.threshold else -1
        return P1, i1, np.sum(q) / max(dt * np.sum(self.d), 1e-300), bad

    def _joint_candidate(self, Jy, inno, pmu):
        r"""The PMU row ``i`` of the best pair "a gross error ``epsilon`` in row ``i`` and a
        step ``delta`` of noise row ``j``", ``nu = e_i epsilon + g_j delta + noise(S)``: the
        generalized likelihood ratio of the pair,

        .. math::

            \Lambda_{ij} = \frac{u_i^2 b_j - 2 u_i a_j h_{ij} + a_j^2 s_i}
                                {s_i b_j - h_{ij}^2}, \qquad
            u = S^{-1} \nu,\; s_i = (S^{-1})_{ii},\; a_j = g_j^T u,\;
            b_j = g_j^T S^{-1} g_j,\; h_{ij} = (S^{-1} g_j)_i

        (``r_i^2`` plus the one-row GLR of the data without row ``i``; ``max(r_i^2, a_j^2 /
        b_j)`` where ``e_i`` and ``g_j`` are collinear in the metric ``S^{-1}``), maximised
        over the PMU rows ``i`` and the noise rows ``j`` that can step; -1 if none can."""
        a, b, ok = self._one_row_steps(Jy, inno)
        if not ok.any():
            return -1
        Ci = inno["Ci"]
        G = Jy[:, :self.n_noise][:, ok]
        a, b = a[ok], b[ok]
        H = Ci.T @ (Ci @ G)                   # S^{-1} G
        s = np.einsum("ij,ij->j", Ci, Ci)     # diag(S^{-1}) (S^{-1} = C^{-T} C^{-1})
        u = inno["u"]
        rows = np.flatnonzero(pmu)
        ui, si, h = u[rows, None], s[rows, None], H[rows]
        den = si * b - h * h
        num = ui * ui * b - 2.0 * ui * a * h + a * a * si
        apart = den > 1e-12 * si * b
        lam = np.where(apart, num / np.where(apart, den, 1.0),
                       np.maximum(ui * ui / si, a * a / b))
        return int(rows[np.argmax(lam.max(axis=1))])

    def _one_row_steps(self, Jy, inno):
        """``a_j = g_j^T S^{-1} nu`` and ``b_j = g_j^T S^{-1} g_j`` for the columns ``g_j``
        of ``J_y`` (the noise rows), and which rows can step (``b_j > 0``, not held): a
        step ``delta`` in row ``j`` has the likelihood ratio ``a_j^2 / b_j`` at its best
        ``delta = a_j / b_j``."""
        G = Jy[:, :self.n_noise]
        CG = inno["Ci"] @ G
        b = np.einsum("ij,ij->j", CG, CG)
        ok = b > 1e-12 * max(b.max(), 1e-300)
        if self._held is not None:
            ok[self._held] = False
        return G.T @ inno["u"], b, ok

    def _change_explains_better(self, Jy, inno, pmu):
        """Whether a step of one noise row explains the innovations better than a gross
        error in one PMU row (generalized likelihood ratios with the full ``S``):
        ``max_j (g_j^T S^{-1} nu)^2 / (g_j^T S^{-1} g_j)`` over the rows that can step
        against ``max_i r_i^2`` over the PMU rows."""
        glr_bad = np.max(inno["r"][pmu] ** 2)
        a, b, ok = self._one_row_steps(Jy, inno)
        glr_change = np.max(a[ok] ** 2 / b[ok]) if ok.any() else 0.0
        return bool(glr_change > glr_bad)

    @property
    def covariance(self) -> np.ndarray:
        """The current posterior covariance ``P`` of ``x`` (dense 2N x 2N; the dense form only)."""
        if self.form != "dense":
            raise ModelError("Tracker.covariance: form='information' keeps the covariance "
                             "on the chordal pattern only (TrackStep.covariance_diag has its "
                             "diagonal); use form='dense' for the full matrix")
        Py = self.Py[:self.n, :self.n]
        return Py if self.Tinv is None else self.Tinv @ Py @ self.Tinv.T

    def _iterate(self, t, x_pred, Py_pred, z, urows, corr, s2):
        """Gauss–Newton on the WLS with the prior (nonlinear rows present), in y."""
        try:
            Lam = np.linalg.inv(Py_pred)
        except np.linalg.LinAlgError:
            raise ModelError(f"Tracker.step at t={t}: the predicted covariance is "
                             f"singular") from None
        w = 1.0 / s2
        zu = z[urows] - corr
        x, dy = x_pred.copy(), np.zeros(self.n)
        nit = 0
        for nit in range(1, self.max_iter + 1):
            zz = np.append(x, 1.0)
            hu = self.model.evaluate(zz)[urows]
            Jy = self._to_y(self.model.jacobian(zz, dense=True)[urows])
            JW = Jy.T * w
            G = JW @ Jy + Lam
            rhs = JW @ (zu - hu) - Lam @ dy
            try:
                step = np.linalg.solve(G, rhs)
            except np.linalg.LinAlgError:
                raise ModelError(f"Tracker.step at t={t}: the gain is singular (the state "
                                 f"is not observable from the prior and the rows "
                                 f"present)") from None
            dy = dy + step
            dx = self._to_x(step)
            x = x + dx
            if np.max(np.abs(dx)) < self.tol:
                break
        else:
            raise _NotConverged
        Jy = self._to_y(self.model.jacobian(np.append(x, 1.0), dense=True)[urows])
        Py = np.linalg.inv((Jy.T * w) @ Jy + Lam)
        return x, dy, Py, nit

    def _iterate_joint(self, x_pred, Pp, z, urows, ta, s2):
        r"""Gauss–Newton on the joint ``a = (y, v)`` of ``transition="trend"`` for a step
        with nonlinear rows and aged values (module docstring, "Aged measurements"), in
        the step's coordinates ``y = T x`` (``T`` fixed), as the iterated EKF in
        covariance form: with ``zeta`` the correction of ``a`` from the prediction
        ``(y_pred, v)``, ``x = x_pred + T^{-1} zeta_y`` and ``G = J(x) T^{-1} E`` (the
        noise rows' columns of the rows' ``J_y`` at the iterate), row ``i`` aged by
        ``tau_i`` is predicted by

        .. math::

            m_i(a) = h_i(x) - \tau_i G_i(x) (v + \zeta_v), \qquad
            H = [J(x) T^{-1},\; -\operatorname{diag}(\tau) G(x)],

            \zeta \leftarrow P_{pred} H^T (H P_{pred} H^T + \operatorname{diag}(s^2))^{-1}
            (z - m(a) + H \zeta)

        (``H`` drops ``-tau_i (dG_i / dy) v``, whose size against ``J_i`` is that of
        ``tau |M v|`` against ``|x|`` (the change of ``x`` over ``tau``): the iteration's
        fixed point is the minimiser of the WLS with the prior up to that relative error
        times the rows' residuals; a row with ``tau_i = 0`` has the scan's own
        ``[J_y, 0]``), until ``max |T^{-1} dzeta_y|`` and
        ``max |dzeta_v| max(tau)`` are below ``tol`` (the residual
        ``z - m(a) + H zeta = z - h(x) + tau G(x) v + J_y(x) zeta_y`` does not depend on
        ``zeta_v``: each iterate is a function of the last ``x``, so the test on ``zeta_v``
        follows the one on ``x``); the posterior
        ``P = P_pred - P_pred H^T S^{-1} H P_pred`` at the solution.  ``s^2`` are the aged
        variances of the prediction.  The covariance form keeps the held rows' zero slopes
        and covariance (``hold_constant``) exactly zero.  Returns ``x``, ``zeta``, ``P``
        and the iterations."""
        n, k = self.n, self.n_noise
        zu = z[urows]
        tmax = float(ta.max()) if ta.size else 0.0
        v0 = self.v
        zeta = np.zeros(n + k)
        x = x_pred

        def rows_at(x, zeta):
            zz = np.append(x, 1.0)
            Jy = self._to_y(self.model.jacobian(zz, dense=True)[urows])
            G = Jy[:, :k]
            H = np.hstack([Jy, -ta[:, None] * G])
            m = self.model.evaluate(zz)[urows] - ta * (G @ (v0 + zeta[n:]))
            return H, m

        for nit in range(1, self.max_iter + 1):
            H, m = rows_at(x, zeta)
            inno = self._innovations(H, Pp, s2, zu - m + H @ zeta)
            new = inno["JyP"].T @ inno["u"]
            dzv = np.max(np.abs(new[n:] - zeta[n:])) * tmax
            zeta = new
            x, x_old = x_pred + self._to_x(zeta[:n]), x
            if max(np.max(np.abs(x - x_old)), dzv) < self.tol:
                break
        else:
            raise _NotConverged
        H, _ = rows_at(x, zeta)
        inno = self._innovations(H, Pp, s2, np.zeros(urows.size))
        Wp = inno["Ci"] @ inno["JyP"]
        return x, zeta, Pp - Wp.T @ Wp, nit

    # ------------------------------------------------------------------ information form
    def _init_information(self):
        """The chordal pattern ``F`` of ``struct(J^T J + T^T T)`` (``J`` the layout's
        Jacobian, ``T`` the transition's), the row pairs of ``J`` and ``T`` on ``F``, the
        prior ``P_0 = p_0 I`` on ``F`` and the process noise's covariance on ``F``."""
        rng = np.random.default_rng(0)
        zr = np.append(rng.uniform(0.5, 1.5, self.n), 1.0)   # generic: no accidental zero
        J = self.model.jacobian(zr)
        pattern = abs(J).T @ abs(J) + sp.eye(self.n)
        if self.spec is not None:
            T = self._transition_matrix(zr[:-1])
            pattern = pattern + abs(T).T @ abs(T)
        self._plan = ChordalPlan(pattern)
        self._lcol = np.repeat(np.arange(self.n), np.diff(self._plan.indptr))
        self._locate = True
        self._jpairs = RowPairs(self._plan, J)
        self._tpairs = RowPairs(self._plan, T) if self.spec is not None else None
        self._J = J.copy()
        self._zd, self._zl = self._plan.zeros()
        self._zd += self.p0
        self._refresh_noise(self.x)

    def _transition_matrix(self, x):
        """``T = [ds/dx; d theta_slack/dx]`` (sparse, 2N x 2N) at ``x``."""
        N, sl = self.N, self.net.slack_index
        Js = sp.csr_matrix(self._spec_model.jacobian(np.append(x, 1.0)))
        r = sp.csr_matrix(([-x[N + sl], x[sl]], ([0, 0], [sl, N + sl])), shape=(1, self.n))
        T = sp.vstack([Js, r], format="csr")
        T.sort_indices()
        return T

    def _refresh_noise(self, x):
        r"""The process noise's covariance on ``F`` at ``x`` with the current rows ``d``:
        ``Q = T^{-1} \mathrm{diag}(d, q_{min}) T^{-T}`` is the selected inverse of
        ``B = T^T \mathrm{diag}(d, 0)^{-1} T`` with every row floored at ``rho max(d)``
        (the slack angle's row, held by the dense form, walks with that floor;
        ``rho`` the first of :data:`NOISE_FLOOR_RATIOS` whose ``B`` factors, kept in
        :attr:`noise_floor`; ``Q = 0`` when every row is 0); voltage space: ``diag(d)``."""
        self._since_lin = 0
        if self.spec is None:
            self._qd, self._ql = self._plan.zeros()
            self._qd[self._plan.iperm] = self.d
            return
        T = self._transition_matrix(x)
        self._T = T
        dq = np.append(self.d, 0.0)
        if not dq.max() > 0:    # process_noise all zero: no noise to floor, Q = 0
            self.noise_floor = None
            self._qd, self._ql = self._plan.zeros()
            return
        for rho in NOISE_FLOOR_RATIOS:
            w = 1.0 / np.maximum(dq, rho * dq.max())
            bd, bl = self._plan.zeros()
            self._tpairs.scatter(T.data, w, bd, bl)
            try:
                Lx, dd = self._plan.factor(bd, bl)
                break
            except np.linalg.LinAlgError:
                continue
        else:
            raise ModelError("Tracker: the power-flow specification Jacobian is singular at "
                             "the current state (a voltage collapsed?); expected a "
                             "power-flow-like state")
        self.noise_floor = rho
        self._qd, self._ql = self._plan.inverse(Lx, dd)

    def _gain(self, Lam, w):
        """``G = Λ + J^T diag(w) J`` on ``F``."""
        gd, gl = Lam[0].copy(), Lam[1].copy()
        self._jpairs.scatter(self._J.data, w, gd, gl)
        return gd, gl

    def _linear_rows(self, x, rows):
        """``h`` and the Jacobian (self._J) at ``x`` for the rows: linear rows keep their
        constant Jacobian; any nonlinear row re-evaluates the model."""
        zz = np.append(x, 1.0)
        if not self.is_linear[rows].all():
            self._J = sp.csr_matrix(self.model.jacobian(zz))
            self._J.sort_indices()
            return self.model.evaluate(zz)[rows]
        return (self._J @ x)[rows] + self._h0[rows]

    def _step_information(self, t, z, present, tau, alarm, truth) -> TrackStep:
        r"""One step in information form (module docstring, "Information form")."""
        plan = self._plan
        dt = 0.0 if self.t is None else t - self.t
        rows = np.flatnonzero(present)
        linear = bool(self.is_linear[rows].all())
        x_pred = self.x + self.trend * dt if self.transition == "holt" else self.x
        fac = self.alarm_inflation if alarm else 1.0
        Cd, Cl = self._zd + (fac * dt) * self._qd, self._zl + (fac * dt) * self._ql
        h = self._linear_rows(x_pred, rows)
        Jd = self._J.data
        s2 = self.sigma2[rows].copy()
        corr = np.zeros(rows.size)
        if tau is not None:
            s2 += tau[rows] * self._jpairs.quad(Jd, rows, self._qd, self._ql)
            if self.transition == "holt":
                corr = -tau[rows] * (self._J @ self.trend)[rows]
        nu = z[rows] - h - corr
        pmu = self.is_pmu[rows]
        S = self._jpairs.quad(Jd, rows, Cd, Cl) + s2
        over = pmu & (np.abs(nu) > self.threshold * np.sqrt(S))
        sudden = int(over.sum()) > self.max_flagged
        raise_by = 0.0
        w = np.zeros(self.m)
        w[rows] = 1.0 / s2
        zc = np.zeros(self.m)
        zc[rows] = z[rows] - corr
        located = None
        if sudden and dt > 0 and linear and self.spec is not None and self._locate:
            located = self._locate_change(t, x_pred, Cd, Cl, S, s2, nu, rows, pmu, w, zc)
        if located is not None:
            Cd, Cl, S, raise_by = located
        elif sudden and dt > 0:
            g = dt * self._jpairs.quad(Jd, rows, self._qd, self._ql)   # every row present
            raise_by = max(np.sum(nu[pmu] ** 2 - S[pmu]) / max(np.sum(g[pmu]), 1e-300), 0.0)
            Cd, Cl = Cd + (raise_by * dt) * self._qd, Cl + (raise_by * dt) * self._ql
            S = S + raise_by * g
        if not linear and dt > 0 and not sudden:
            self._screen_scan(nu, np.sqrt(S), pmu, rows)
        nin = nu / np.sqrt(S)
        try:
            Lam = plan.completion_gram(Cd, Cl)
        except np.linalg.LinAlgError:
            raise ModelError(f"Tracker.step at t={t}: the predicted covariance has no "
                             f"positive definite completion") from None
        flagged = np.zeros(rows.size, dtype=bool)
        x, G, fac_G, nit = self._update_information(t, x_pred, Lam, w, zc, rows, linear)
        Z = plan.inverse(*fac_G)
        if not sudden and dt > 0:
            # the largest normalised innovation nu_i / sqrt(S_i): S_i uses the predicted
            # covariance on F only, which the information form carries exactly (the
            # posterior's whitened residual of the dense form depends on the completion:
            # on case2869pegase it flagged clean rows in 0.68 of the frames)
            ar = np.where(pmu, np.abs(nin), 0.0)
            worst = int(np.argmax(ar))
            if ar[worst] > self.threshold:
                # within `settle` steps of a change an unconfirmed candidate is left alone
                # (calling it a change again only inflated the identified rows d)
                settling = self._since_sudden < self.settle
                r = zc[rows] - self._linear_rows(x, rows)
                if not (settling and ar[worst] <= SETTLE_FACTOR * self.threshold):
                    flagged[worst] = True
                    i = rows[worst]
                    if linear:   # the row's removal, exact: a rank-one downdate
                        x, G, Z = self._remove_row(i, w[i], r[worst], x, G, Z, fac_G)
                        w[i] = 0.0
                    else:
                        w[i] = 0.0
                        self._linear_rows(x_pred, rows)
                        x, G, fac_G, nit = self._update_information(t, x_pred, Lam, w, zc,
                                                                    rows, linear)
                        Z = plan.inverse(*fac_G)
        use = ~flagged
        if self.adaptive and dt > 0 and not self._unresolved:
            k = self.n_noise
            if self.spec is None:
                dy = (x - x_pred)
                dP = (Z[0] - self._zd)[plan.iperm]
            else:
                dy = self._T @ (x - x_pred)
                dP = self._tpairs.quad(self._T.data, np.arange(k), Z[0] - self._zd,
                                       Z[1] - self._zl)
            num = (dy[:k] ** 2 + dP[:k]) / dt
            self._identify(num, sudden, nin[pmu & use])
        nees = float("nan")
        if truth is not None:
            e = x - truth
            nees = float(e @ plan.matvec(*G, e))
        if self.transition == "holt" and dt > 0 and linear:
            self.trend = self.beta * (x - self.x) / dt + (1 - self.beta) * self.trend
        self.x, self.t = x, t
        self._unresolved = self._unresolved and not self._resolves(rows, linear)
        self._zd, self._zl = Z
        self._since_sudden = 0 if sudden else self._since_sudden + 1
        self._since_lin += 1
        if not linear or sudden or self._since_lin >= RELINEARIZE_EVERY:
            self._refresh_noise(x)
        out = self._result(t, x, rows, nu, nin, flagged, sudden, alarm, fac + raise_by, nees,
                           nit)
        object.__setattr__(out, "_cov_diag", Z[0][plan.iperm].copy())
        return out

    def _locate_change(self, t, x_pred, Cd, Cl, S, s2, nu, rows, pmu, w, zc):
        r"""The dense form's sudden-change rule in the information form (a PMU frame): the
        step's process noise raised where a step of one noise row explains the innovations.

        ``S^{-1} nu = R^{-1} (z - h(x_post))`` at the posterior of the unraised prior, so
        ``a = (T^{-T} J^T S^{-1} nu)_{1..k}`` costs one solve with ``T^T``; for the
        :data:`LOCATE_CANDIDATES` rows of the largest ``|a_j|`` (not held),
        ``b_j = g_j^T R^{-1} g_j - c_j^T G^{-1} c_j`` with ``g_j = J T^{-1} e_j`` and
        ``c_j = J^T R^{-1} g_j`` (``S^{-1} = R^{-1} - R^{-1} J G^{-1} J^T R^{-1}``).  The
        weights ``exp(a_j^2 / 2 b_j)`` over the candidates, the size by covariance matching
        over the PMU rows, ``C += sum_j q_j (T^{-1} e_j)(T^{-1} e_j)^T`` on ``F``.  Returns
        the raised ``(C_d, C_l)``, ``S`` and the raise relative to ``dt d``, or None when the
        raise leaves a PMU row over the threshold (the caller then raises in the shape of
        ``d``)."""
        plan, k = self._plan, self.n_noise
        try:
            Lam = plan.completion_gram(Cd, Cl)
        except np.linalg.LinAlgError:
            return None
        x, _, fac_G, _ = self._update_information(t, x_pred, Lam, w, zc, rows, True)
        u = np.zeros(self.m)
        u[rows] = (zc[rows] - self._linear_rows(x, rows)) / s2
        lu = splu(sp.csc_matrix(self._T))
        a = lu.solve(self._J.T @ u, trans="T")[:k]
        score = np.abs(a)
        if self._held is not None:
            score[self._held] = -1.0
        cand = np.argsort(-score)[:LOCATE_CANDIDATES]
        cand = cand[score[cand] > 0]
        if cand.size == 0:
            return None
        E = np.zeros((self.n, cand.size))
        E[cand, np.arange(cand.size)] = 1.0
        Mc = lu.solve(E)                          # the candidates' columns of T^{-1}
        G = (self._J @ Mc)[rows].T                # g_j, one per row of G
        Wg = np.zeros((self.m, cand.size))
        Wg[rows] = G.T / s2[:, None]
        Cj = self._J.T @ Wg                       # c_j = J^T R^{-1} g_j, one per column
        b = np.sum(G * (G / s2), 1) - np.array([c @ plan.solve(*fac_G, c) for c in Cj.T])
        ok = b > 1e-12 * max(b.max(), 1e-300)
        if not ok.any():
            return None
        wt = _one_row_weights(a[cand], b, ok)
        excess = np.sum(nu[pmu] ** 2 - S[pmu])
        denom = np.sum((G[:, pmu] ** 2).T @ wt)
        if not excess > 0 or not denom > 0:
            return None
        q = excess / denom * wt
        Cd, Cl, S = Cd.copy(), Cl.copy(), S + (G ** 2).T @ q
        colp = self._lcol
        for qj, mj in zip(q, Mc.T):
            if qj > 0:
                mp = mj[plan.perm]
                Cd += qj * mp ** 2
                Cl += qj * mp[plan.indices] * mp[colp]
        if np.any(np.abs(nu[pmu]) > self.threshold * np.sqrt(S[pmu])):
            return None
        dt_d = max((t - self.t) * np.sum(self.d), 1e-300)
        return Cd, Cl, S, float(np.sum(q) / dt_d)

    def _remove_row(self, i, wi, ri, x, G, Z, fac_G):
        r"""The posterior without row ``i`` (weight ``w_i``, residual ``r_i`` at ``x``) by
        Sherman–Morrison: with ``u = G^{-1} a_i`` and ``c = w_i / (1 - w_i a_i^T u)``,
        ``x' = x - c r_i u``, ``G' = G - w_i a_i a_i^T`` and ``Z' = Z + c u u^T`` on ``F``
        (the selected inverse of ``G'``: entries of the rank-one update of ``G^{-1}``)."""
        plan = self._plan
        a = np.zeros(self.n)
        lo, hi = self._J.indptr[i], self._J.indptr[i + 1]
        a[self._J.indices[lo:hi]] = self._J.data[lo:hi]
        u = plan.solve(*fac_G, a)
        c = wi / (1.0 - wi * (a @ u))
        wd = np.zeros(self.m)
        wd[i] = -wi
        gd, gl = G[0].copy(), G[1].copy()
        self._jpairs.scatter(self._J.data, wd, gd, gl)
        up = u[plan.perm]
        zd = Z[0] + c * up ** 2
        zl = Z[1] + c * up[plan.indices] * up[self._lcol]
        return x - (c * ri) * u, (gd, gl), (zd, zl)

    def _update_information(self, t, x_pred, Lam, w, zc, rows, linear):
        r"""Gauss–Newton on ``sum_i w_i (z_i - h_i(x))^2 + (x - x_pred)^T Λ (x - x_pred)``
        from ``x_pred``: the prior enters as the pseudo-measurements
        ``D'^{1/2} (I + L')^T P (x - x_pred) = 0`` of the completion's factor, the gain is
        ``G = Λ + J^T W J`` on ``F``; one step when every row is linear.  Returns the
        state, ``G`` and its factor at the solution, and the iterations."""
        plan = self._plan
        x = x_pred.copy()
        nit = 0
        for nit in range(1, self.max_iter + 1):
            h = self._linear_rows(x, rows)
            res = np.zeros(self.m)
            res[rows] = zc[rows] - h
            G = self._gain(Lam, w)
            rhs = self._J.T @ (w * res) - plan.matvec(*Lam, x - x_pred)
            try:
                fac = plan.factor(*G)
            except np.linalg.LinAlgError:
                raise ModelError(f"Tracker.step at t={t}: the gain is singular (the state "
                                 f"is not observable from the prior and the rows "
                                 f"present)") from None
            dx = plan.solve(*fac, rhs)
            x = x + dx
            if linear or np.max(np.abs(dx)) < self.tol:
                break
        else:
            raise _NotConverged
        if not linear:
            self._linear_rows(x, rows)
            G = self._gain(Lam, w)
            fac = plan.factor(*G)
        return x, G, fac, nit

"""The IEEE 30 wind scenario of the paper's Figs. 8 and 9: truth, streams and estimators.

The scenario starts before t = 0 (``warmup``) so that the monitor has a full window of
pre-event data when the wind switches on at 2 s: the correlation dimension needs hundreds
of samples and cannot see an event 60 samples into a stream.  The estimators start at the
scan at t = 0 (the monitor is fed from the first frame).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ScenarioError
from ..solvers import CRITERIA
from ._checks import check_flag, check_int
from .estimators import StreamRun, run_estimators
from .profiles import Scenario, make_scenario
from .streams import Streams, make_streams

__all__ = ["ScenarioRun", "run_scenario", "WARMUP_S", "SPAN_S"]

#: Seconds of monitor warm-up before t = 0 (a shorter warm-up changes what the monitor has
#: learnt before the first event: seed 0 with 8 s misses the 14 s event).
WARMUP_S = 20.0
#: The reported span ``[0, SPAN_S)`` s: wind at bus 4 from 2 s to 14 s, then 6 s after it.
SPAN_S = 20.0


@dataclass(frozen=True, eq=False)
class ScenarioRun:
    """The wind scenario, its streams and the estimator runs.

    Attributes
    ----------
    scenario : Scenario
    streams : Streams
    runs : dict
        label -> :class:`StreamRun`; the first label is the solver of the main run, the
        others (if any) re-run the solver-based estimators with another solver.
    seconds : float
        Wall time of :func:`run_scenario`.
    """

    scenario: Scenario = field(repr=False)
    streams: Streams = field(repr=False)
    runs: dict = field(repr=False)
    seconds: float

    @property
    def main(self) -> StreamRun:
        return self.runs[next(iter(self.runs))]


def run_scenario(*, method: str = "paper", compare: str | None = "curvilinear",
                 seed: int = 0, progress: bool = False) -> ScenarioRun:
    """The IEEE 30 wind scenario of ``[-WARMUP_S, SPAN_S)``, its streams and the estimators.

    Parameters
    ----------
    method : str
        Solver of the hybrid and proposed estimators in the main run (default Algorithm I),
        a WLS method (``pmuse_opt.solvers.CRITERIA["wls"]``).
    compare : str or None
        A second solver for the hybrid and proposed estimators (default ``"curvilinear"``),
        a WLS method; None (or equal to ``method``) skips the second run.
    seed : int
        Seed of the scenario (load noise, gusts); the streams use ``seed + 1``.
    progress : bool
        Progress bars.

    Returns
    -------
    ScenarioRun

    Raises
    ------
    ScenarioError
        On an invalid argument, before the scenario is made.
    """
    for name, value in (("method", method), ("compare", compare)):
        # a WLS method (the estimators' objective), checked here, before the scenario is made
        if not (value is None and name == "compare") and value not in CRITERIA["wls"]:
            raise ScenarioError(f"`{name}` must be a WLS method, one of "
                                f"{sorted(CRITERIA['wls'])}"
                                f"{' or None' if name == 'compare' else ''}; got {value!r}")
    seed = check_int(seed, "seed")
    progress = check_flag(progress, "progress")
    t0 = time.perf_counter()
    sc = make_scenario("case30", t_start=-WARMUP_S, t_end=SPAN_S, seed=int(seed),
                       progress=progress)
    st = make_streams(sc, seed=int(seed) + 1)
    start = int(st.scada_frames[np.searchsorted(sc.t[st.scada_frames], -1e-9)])
    runs = {method: run_estimators(st, method=method, start=start, progress=progress)}
    if compare is not None and compare != method:
        runs[compare] = run_estimators(st, method=compare, names=("hybrid", "proposed"),
                                       start=start, progress=progress)
    return ScenarioRun(scenario=sc, streams=st, runs=runs, seconds=time.perf_counter() - t0)

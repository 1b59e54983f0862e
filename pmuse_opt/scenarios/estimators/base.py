r"""The protocol of a streaming estimator: set up once, re-anchored at each scan, updated per frame.

A run over a :class:`~pmuse_opt.scenarios.Streams` (:func:`~.runner.run_estimators`) builds one
:class:`StreamSetup` (models and weights shared by every estimator), creates each estimator
from it, and then, frame by frame:

* at a SCADA scan, computes the *scan estimate* ``v_s`` (WLS on the fresh scan plus the
  PMU frame of that instant) and calls :meth:`StreamEstimator.scan` on every estimator: the
  estimate of an estimator at a scan frame is ``v_s``, unless it ``answers_scan`` (its
  ``scan`` returns its own :class:`FrameEstimate`, e.g. the tracker fusing the scan with its
  prior; :attr:`~.runner.StreamRun.answered_scan` lists them);
* between scans, calls :meth:`StreamEstimator.frame`, which returns a :class:`FrameEstimate`.

Adding an estimator means one module with a subclass and one line in
:data:`~.registry.ESTIMATORS`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ...build import model_targets
from ...measurements import MeasurementSet
from ...quadratic import QuadraticModel
from ...solvers.frames import FRAME_METHODS, FrameSolver
from ..streams import Streams

__all__ = ["StreamSetup", "Frame", "FrameEstimate", "StreamEstimator", "frame_solver",
           "targets_of"]


@dataclass(frozen=True, eq=False)
class StreamSetup:
    """What every estimator of a run shares; built once before the first frame.

    Attributes
    ----------
    streams : Streams
    model : QuadraticModel
        The SCADA + PMU model: rows ``0 .. n_scada - 1`` are the SCADA scan, the others the
        PMU frame (``MeasurementSet.concat([streams.scada, streams.pmu])``); its targets
        are the readings through :func:`targets_of` (a correlated pair's second row
        whitened, as :func:`pmuse_opt.model_targets`).
    w_scada, w_pmu : ndarray
        Weights ``1 / sigma`` of the SCADA and PMU rows.
    method : str
        Solver (a name of :data:`pmuse_opt.solvers.METHODS`) of the estimators that solve a
        nonlinear WLS problem at every frame.
    max_iter : int
        Iteration limit of that solver.
    xtol : float
        Its step tolerance (``xtol`` of :func:`pmuse_opt.solve`, default 1e-12).
    fast_frames : bool
        Whether those estimators solve their frames with a
        :class:`~pmuse_opt.solvers.frames.FrameSolver` (set up once, warm-started, the same
        iterates as :func:`pmuse_opt.solve` to rounding) when ``method`` is one it runs
        (``"curvilinear"``, ``"gauss-newton"``); otherwise, and always for Algorithm I,
        :func:`pmuse_opt.solve` at every frame.
    """

    streams: Streams = field(repr=False)
    model: QuadraticModel = field(repr=False)
    w_scada: np.ndarray = field(repr=False)
    w_pmu: np.ndarray = field(repr=False)
    method: str = "paper"
    max_iter: int = 300
    fast_frames: bool = True
    xtol: float = 1e-12

    @property
    def n_scada(self) -> int:
        return int(self.w_scada.size)


@dataclass(frozen=True, eq=False)
class Frame:
    """One PMU instant as an estimator sees it.

    Attributes
    ----------
    index : int
        Frame number ``k``.
    scan : int
        Index of the most recent SCADA scan (``streams.scada_values[scan]``).
    pmu_values : ndarray
        The PMU frame ``m_k`` (``streams.pmu_values[k]``).
    scada_weight : float
        The monitor's factor for the weights of the (old) SCADA scan at this frame,
        ``scada_weight(age, lambda)`` of :mod:`pmuse_opt.monitor`.
    alarm : bool
        Whether the monitor alarmed an event at this frame.
    """

    index: int
    scan: int
    pmu_values: np.ndarray = field(repr=False)
    scada_weight: float = 1.0
    alarm: bool = False


@dataclass(frozen=True, eq=False)
class FrameEstimate:
    """An estimator's answer at one frame: the Cartesian state ``[v_x; v_y]``.

    ``iterations`` is 0 for closed-form updates; ``success`` is False where the frame's
    solver did not report success (the state is then its last iterate).
    """

    state: np.ndarray
    iterations: int = 0
    success: bool = True


class StreamEstimator(ABC):
    """A hybrid SCADA + PMU estimator that runs over a stream.

    Subclasses set :attr:`name`, build what they reuse in ``__init__`` (called once, before
    the first frame), may refresh it in :meth:`on_scan`, and implement :meth:`update`.

    Attributes
    ----------
    name : str
        Registry name.
    uses_solver : bool
        Whether ``method`` / ``max_iter`` of the run apply to it.
    uses_monitor : bool
        Whether it reads ``Frame.scada_weight`` or ``Frame.alarm``; the monitor's time is
        then added to its time per frame.
    answers_scan : bool
        Whether :meth:`scan` returns its own :class:`FrameEstimate` for the scan frame
        (e.g. a tracker fusing the scan with its prior) instead of taking ``v_s``.
    takes_dropouts : bool
        Whether it leaves out a PMU whose voltage phasor reads below
        :data:`pmuse_opt.tracking.DROPOUT_VM` (a dropout filled with zeros); a run with an
        estimator that does not refuses such a stream before the first frame.
    previous : ndarray
        Its estimate at the previous frame (``v_s`` right after a scan).
    scan_state : ndarray
        The last scan estimate ``v_s``.
    """

    name: ClassVar[str] = ""
    uses_solver: ClassVar[bool] = False
    uses_monitor: ClassVar[bool] = False
    answers_scan: ClassVar[bool] = False
    takes_dropouts: ClassVar[bool] = False

    def __init__(self, setup: StreamSetup):
        self.setup = setup
        self.scan_state = setup.streams.scenario.net.flat_state()
        self.previous = self.scan_state

    def scan(self, frame: Frame, scan_state: np.ndarray) -> "FrameEstimate | None":
        """Re-anchor at a SCADA scan: the estimate at this frame is ``scan_state``.

        Returns None; an estimator with ``answers_scan`` overrides it and returns its own
        estimate of the scan frame (the runner records that one).
        """
        self.scan_state = scan_state
        self.previous = scan_state
        self.on_scan(frame)
        return None

    def on_scan(self, frame: Frame) -> None:
        """Refresh what is reused until the next scan (default: nothing)."""

    def frame(self, frame: Frame) -> FrameEstimate:
        """Estimate at a frame between scans (calls :meth:`update`, remembers the state)."""
        out = self.update(frame)
        self.previous = out.state
        return out

    @abstractmethod
    def update(self, frame: Frame) -> FrameEstimate:
        """The estimate at ``frame`` from :attr:`previous`, :attr:`scan_state` and the frame."""


def targets_of(ms: MeasurementSet):
    """The map from readings of ``ms`` (its row order) to the targets of its model rows:
    :func:`pmuse_opt.model_targets` (a correlated pair's second row whitened) when ``ms``
    has pairs, else the readings themselves (no copy, on the per-frame path)."""
    if ms.has_pairs:
        return lambda values: model_targets(ms, values)
    return lambda values: values


def frame_solver(setup: StreamSetup, model: QuadraticModel) -> FrameSolver | None:
    """The :class:`~pmuse_opt.solvers.frames.FrameSolver` of ``model`` for the run's method,
    or None when the frames go through :func:`pmuse_opt.solve` (``setup.fast_frames`` off,
    or a method it does not run, e.g. Algorithm I)."""
    if setup.fast_frames and setup.method in FRAME_METHODS:
        return FrameSolver(model, method=setup.method, max_iter=setup.max_iter,
                           xtol=setup.xtol)
    return None

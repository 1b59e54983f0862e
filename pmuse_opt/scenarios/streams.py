"""Measurement streams of a scenario: PMUs at 30 Hz, SCADA scans every 2 s.

PMUs (at chosen buses) report their bus voltage phasor and the current phasors of their
incident branches at every instant of the scenario, with noise ``sigma_pmu``.  SCADA
reports the full plan (P/Q injections, P/Q flows at both ends, |V|^2) every
``scada_period`` seconds, with noise ``sigma_scada``; a scan is a snapshot of the truth
at its time stamp (real scans are skewed over the period; that is not modelled).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ScenarioError
from ..measurements import MeasurementSet, Plan, measurement_values, synthesize
from ._checks import check_index, check_int, check_real
from .profiles import Scenario

__all__ = ["Streams", "make_streams"]


@dataclass(frozen=True, eq=False)
class Streams:
    """Noisy PMU and SCADA streams of a :class:`Scenario`.

    Attributes
    ----------
    scenario : Scenario
    pmu, scada : MeasurementSet
        The measurement structure (kinds, locations, sigma) of one PMU frame and of one
        SCADA scan; the values are those of the first frame / scan.
    pmu_values : ndarray, shape (n_frames, len(pmu))
    scada_frames : ndarray of int
        Frame index of each SCADA scan.
    scada_values : ndarray, shape (n_scans, len(scada))
    """

    scenario: Scenario
    pmu: MeasurementSet
    scada: MeasurementSet
    pmu_values: np.ndarray = field(repr=False)
    scada_frames: np.ndarray
    scada_values: np.ndarray = field(repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.pmu_values.shape[0])

    def last_scan(self, k: int) -> int:
        """Index of the most recent SCADA scan at frame ``k`` (-1 before the first);
        ``-n_frames <= k < n_frames`` (negative from the end)."""
        return self._last_scan(check_index(k, "k", self.n_frames))

    def _last_scan(self, k: int) -> int:
        """:meth:`last_scan` of a checked frame index (the runners' per-frame path)."""
        return int(np.searchsorted(self.scada_frames, k, side="right") - 1)

    def pmu_at(self, k: int) -> MeasurementSet:
        """The PMU frame ``k`` (``-n_frames <= k < n_frames``, negative from the end) as a
        MeasurementSet."""
        k = check_index(k, "k", self.n_frames)
        return self.pmu.replace(value=self.pmu_values[k],
                                t=np.full(len(self.pmu), self.scenario.t[k]))

    def scada_at(self, s: int) -> MeasurementSet:
        """The SCADA scan ``s`` (``-len(scada_frames) <= s < len(scada_frames)``, negative
        from the end) as a MeasurementSet."""
        s = check_index(s, "s", self.scada_frames.size)
        k = int(self.scada_frames[s])
        return self.scada.replace(value=self.scada_values[s],
                                  t=np.full(len(self.scada), self.scenario.t[k]))


def make_streams(scenario: Scenario, *, pmu=(1, 10, 12, 27), scada_period=2.0,
                 sigma_pmu=0.002, sigma_scada=0.01, seed=0) -> Streams:
    """PMU frames at every instant and SCADA scans every ``scada_period`` seconds.

    Parameters
    ----------
    scenario : Scenario
    pmu : sequence of int
        PMU buses (each reports its voltage and the currents of its branches); the default
        is the paper's IEEE 30 placement: give your own for another case.
    scada_period : float
        Seconds between SCADA scans (at least one PMU frame); the first scan is at frame 0.
    sigma_pmu, sigma_scada : float
        Noise standard deviations (p.u.), also recorded as the measurements' sigma.
    seed : int
        Seed of the noise.

    Raises
    ------
    ScenarioError
        On an invalid argument (a PMU bus that does not exist raises the
        ``MeasurementError`` of :func:`pmuse_opt.synthesize`).
    """
    if not isinstance(scenario, Scenario):
        raise ScenarioError(f"`scenario` must be a Scenario (from make_scenario); got "
                            f"{type(scenario).__name__}")
    for name, value in (("scada_period", scada_period), ("sigma_pmu", sigma_pmu),
                        ("sigma_scada", sigma_scada)):
        check_real(value, name, positive=True)
    seed = check_int(seed, "seed")
    if not scada_period * scenario.rate >= 1.0:
        raise ScenarioError(f"`scada_period` = {scada_period} s is shorter than one PMU frame "
                            f"(1 / {scenario.rate} Hz = {1.0 / scenario.rate:.6g} s); a scan "
                            f"falls at most once per frame")
    if isinstance(pmu, (str, bytes)) or not hasattr(pmu, "__iter__"):
        raise ScenarioError(f"`pmu` must be a non-empty sequence of bus ids; got {pmu!r}")
    pmu = tuple(pmu)  # once: an iterator is consumed by reading it
    if not pmu:
        raise ScenarioError(f"`pmu` must be a non-empty sequence of bus ids; got {pmu!r}")
    net, t = scenario.net, scenario.t
    rng = np.random.default_rng(seed)
    # structure (kinds, locations, sigma) of one frame / scan; values are set below
    pmu_set = synthesize(net, scenario.V[0], Plan(scada=False, pmu=tuple(pmu)),
                         record_sigma=sigma_pmu)
    scada_set = synthesize(net, scenario.V[0], "scada", record_sigma=sigma_scada)
    args_p = (pmu_set.kind, pmu_set.bus, pmu_set.branch, pmu_set.side)
    args_s = (scada_set.kind, scada_set.bus, scada_set.branch, scada_set.side)
    pmu_values = np.array([measurement_values(net, V, *args_p) for V in scenario.V])
    pmu_values += sigma_pmu * rng.standard_normal(pmu_values.shape)
    step = scada_period * scenario.rate
    frames = np.unique(np.round(np.arange(0, t.size, step)).astype(int))
    frames = frames[frames < t.size]
    scada_values = np.array([measurement_values(net, scenario.V[k], *args_s) for k in frames])
    scada_values += sigma_scada * rng.standard_normal(scada_values.shape)
    pmu_set = pmu_set.replace(value=pmu_values[0])
    scada_set = scada_set.replace(value=scada_values[0])
    return Streams(scenario=scenario, pmu=pmu_set, scada=scada_set, pmu_values=pmu_values,
                   scada_frames=frames, scada_values=scada_values)

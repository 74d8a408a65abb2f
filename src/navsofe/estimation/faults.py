"""Faults injected in the truth: what the filter does not model and residual monitoring must catch.

A fault changes the simulated world only; the filter is not told (seed §5.2.1: a 1e6 ft bias
put on one satellite's pseudorange to check that the residual monitor rejects it):

* ``step``: z_j(t) = h_j(x, t) + v_j + b for t >= t_f (a bias switched on);
* ``ramp``: ... + c (t - t_f) for t >= t_f (a slowly growing error, caught only once
  |r| > k sqrt(h P h^T + R), later than a step);
* ``outlier``: ... + b at the single epoch t = t_f;
* ``state_jump``: the truth state x_i jumps by b at the end of the propagation step that
  contains t_f (x_i <- x_i + b), in every run.

``j`` is one component of one measurement: its label (``"ch1"``, ``"beacon2"``, as in the
output's ``scalar_component``) or its position in h(x, t) (0-based). Monte Carlo runs see the
faults in every run; a covariance-mode run adds the *fault response*, the noise-free run of the
linearised filter (x0 = mean, w = v = 0: for a linear model the mean of the Monte Carlo error
that the faults cause), with its residual monitoring, so the detection time is known without
sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navsofe.estimation.system import System

__all__ = ["Fault", "FAULT_KINDS", "FaultedMeasurement", "with_faults", "detection_times", "ZeroStream"]

FAULT_KINDS = ("step", "ramp", "outlier", "state_jump")


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` (:data:`FAULT_KINDS`), onset ``time`` [s], ``size`` (measurement or state
    units, SI), ``rate`` (ramp, units/s), ``measurement`` and ``component`` (label or 0-based
    position), or ``state`` (the truth state's model index) for a state jump."""

    kind: str
    time: float
    size: float = 0.0
    rate: float = 0.0
    measurement: str | None = None
    component: str | int = 0
    state: int | None = None
    label: str = ""

    def offset(self, t: float) -> float:
        """The fault's contribution to the measurement at time t (0 before the onset)."""
        if self.kind == "step":
            return self.size if t >= self.time - 1e-9 else 0.0
        if self.kind == "ramp":
            return self.rate * (t - self.time) if t > self.time else 0.0
        if self.kind == "outlier":
            return self.size if abs(t - self.time) <= 1e-9 else 0.0
        return 0.0

    def position(self, components: list[str]) -> int | None:
        """The fault's component in h(x, t) given the labels at t (None: not there then)."""
        if isinstance(self.component, str):
            return components.index(self.component) if self.component in components else None
        return self.component if self.component < len(components) else None


class FaultedMeasurement:
    """A truth measurement with faults on its components: h_faulted(x, t) = h(x, t) + f(t).
    Everything else (Jacobian, noise, schedule, quantisation) is the wrapped measurement's."""

    def __init__(self, inner, faults: list[Fault]) -> None:
        self.inner = inner
        self.faults = list(faults)

    def __getattr__(self, name: str):
        if name == "inner" or name.startswith("__"):  # unpickling (worker processes) sets inner later
            raise AttributeError(name)
        return getattr(self.inner, name)

    def h(self, x: np.ndarray, t: float) -> np.ndarray:
        z = np.array(self.inner.h(x, t), dtype=float)
        comps = None
        for f in self.faults:
            off = f.offset(t)
            if off:
                comps = self.inner.components(t) if comps is None else comps
                j = f.position(comps)
                if j is not None:
                    z[..., j] += off
        return z


def with_faults(truth: System, faults: list[Fault]) -> System:
    """The truth system with its faulted measurements wrapped (the same object without faults)."""
    on = [f for f in faults if f.kind != "state_jump"]
    if not on:
        return truth
    meas = [FaultedMeasurement(m, [f for f in on if f.measurement == m.name])
            if any(f.measurement == m.name for f in on) else m for m in truth.measurements]
    return System(truth.dynamics, meas)


def detection_times(faults: list[Fault], truth: System, scalar_times, scalar_types, scalar_components,
                    rejected, n_runs: int) -> list[float | None]:
    """Per measurement fault: the first update at or after its onset on its component that at
    least half the runs rejected (None: never caught; state jumps: None)."""
    out: list[float | None] = []
    times = np.asarray(scalar_times, float)
    rej = np.asarray(rejected)
    for f in faults:
        hit = None
        if f.kind != "state_jump":
            m = truth.measurement(f.measurement)
            for k in np.flatnonzero((np.asarray(scalar_types) == f.measurement) & (times >= f.time - 1e-9)):
                comp = str(scalar_components[k])
                if isinstance(f.component, str):
                    match = comp == f.component
                else:
                    comps = list(m.components(float(times[k])))
                    match = comp in comps and comps.index(comp) == f.component
                if match and 2 * int(rej[k]) >= n_runs:
                    hit = float(times[k])
                    break
        out.append(hit)
    return out


class ZeroStream:
    """A stand-in for a run's random stream that draws zeros (the noise-free fault response)."""

    def standard_normal(self, size=None, out=None):
        if out is not None:  # as numpy's Generator: fill ``out`` in place
            out[...] = 0.0
            return out
        return np.zeros(size if size is not None else ())

"""Receiver clock from the oscillator's Allan-variance coefficients (docs/gps-ins.md §10).

The oscillator's one-sided fractional-frequency PSD is the power law
S_y(f) = h0 + h−1/f + h−2/f² (white, flicker and random-walk frequency modulation), whose
Allan variance is (Barnes et al. 1971, "Characterization of frequency stability", IEEE Trans.
IM-20)

    σ_y²(τ) = h0/(2τ) + 2 ln2 · h−1 + (2π²/3) h−2 τ.

The clock states, in range units (c = speed of light): bias b [m], drift d [m/s] and, for the
flicker part, n first-order Markov frequency states f_k [m/s]:

    db/dt = d + Σ f_k + w_b,     S_b = c² h0/2           (white FM: phase random walk)
    dd/dt = w_d,                 S_d = c² 2π² h−2        (random-walk FM)
    df_k/dt = −f_k/τ_k + w_k,    S_k = 2 c² σ_k²/τ_k,  σ_k² = h−1 ln r

The white and random-walk terms are the two-state clock of Brown & Hwang (Introduction to
Random Signals and Applied Kalman Filtering, the clock model with S_f = h0/2 and
S_g = 2π²h−2 after Van Dierendonck, McGraw & Brown 1984, "Relationship between Allan variances
and Kalman filter parameters", 16th PTTI). Flicker FM has no finite-state form; it is
approximated by the superposition of relaxation processes with log-uniform time constants
(van der Ziel 1950): with τ_k spaced by the ratio r, Σ 4σ_k²τ_k/(1 + (2πfτ_k)²) ≈ σ_k²/(f ln r)
for 1/(2πτ_max) ≪ f ≪ 1/(2πτ_min), i.e. h−1 = σ_k²/ln r. With the default τ_k = 0.3 s … 30 000 s
(one per decade) the flicker part's Allan deviation is within 6 % of 2 ln2 h−1 for
1 s ≤ τ ≤ 10⁴ s, and the presets' whole Allan deviation within 1.3 % of the formula
(:meth:`AllanClock.model_allan_variance`, the exact Allan variance of these states).

Presets (Brown & Hwang's table of typical oscillators, after Van Dierendonck et al. 1984):

| preset | h0 [s] | h−1 | h−2 [1/s] |
|---|---|---|---|
| tcxo | 2e-19 | 7e-21 | 2e-20 |
| ocxo | 8e-20 | 2e-21 | 4e-23 |
| rubidium | 2e-20 | 7e-24 | 4e-29 |
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navsofe.earth import C_LIGHT

#: h0 [s], h−1 [1], h−2 [1/s] of the presets
PRESETS: dict[str, tuple[float, float, float]] = {
    "tcxo": (2e-19, 7e-21, 2e-20),
    "ocxo": (8e-20, 2e-21, 4e-23),
    "rubidium": (2e-20, 7e-24, 4e-29),
}

#: Default correlation times [s] of the flicker-frequency Markov states (one per decade)
FLICKER_TAUS: tuple[float, ...] = (0.3, 3.0, 30.0, 300.0, 3000.0, 30000.0)


def allan_variance(h0: float, hm1: float, hm2: float, tau: np.ndarray) -> np.ndarray:
    """σ_y²(τ) = h0/(2τ) + 2 ln2 h−1 + (2π²/3) h−2 τ of the power-law oscillator (Barnes et al. 1971)."""
    tau = np.asarray(tau, dtype=float)
    return h0 / (2.0 * tau) + 2.0 * np.log(2.0) * hm1 + (2.0 * np.pi**2 / 3.0) * hm2 * tau


def markov_allan_variance(var: float, tc: float, tau: np.ndarray) -> np.ndarray:
    """Allan variance of a first-order Markov frequency of variance ``var`` and time constant ``tc``:
    σ²/x² (2x − 3 + 4e^{−x} − e^{−2x}), x = τ/τ_c."""
    x = np.asarray(tau, dtype=float) / tc
    return var / x**2 * (2.0 * x - 3.0 + 4.0 * np.exp(-x) - np.exp(-2.0 * x))


@dataclass(frozen=True)
class AllanClock:
    """The clock's noise: h-coefficients and the flicker states' correlation times [s]."""

    h0: float
    hm1: float
    hm2: float
    flicker_taus: tuple[float, ...] = FLICKER_TAUS

    def __post_init__(self) -> None:
        if min(self.h0, self.hm1, self.hm2) < 0:
            raise ValueError("the h-coefficients must be non-negative")
        taus = np.asarray(self.flicker_taus, dtype=float)
        if self.hm1 > 0:
            if len(taus) < 2 or np.any(taus <= 0) or np.any(np.diff(taus) <= 0):
                raise ValueError("clock_flicker_taus: expected at least two increasing positive times")

    @classmethod
    def preset(cls, name: str, flicker_taus: tuple[float, ...] = FLICKER_TAUS) -> AllanClock:
        return cls(*PRESETS[name], flicker_taus=tuple(flicker_taus))

    @property
    def n_flicker(self) -> int:
        """Flicker states (none without flicker FM)."""
        return len(self.flicker_taus) if self.hm1 > 0 else 0

    @property
    def ratio(self) -> float:
        """Mean spacing ratio r of the flicker time constants (geometric)."""
        t = np.asarray(self.flicker_taus, dtype=float)
        return float((t[-1] / t[0]) ** (1.0 / (len(t) - 1)))

    @property
    def flicker_var(self) -> float:
        """σ_k² = h−1 ln r of each flicker state (fractional frequency, dimensionless²)."""
        return self.hm1 * np.log(self.ratio)

    def white_fm_psd(self) -> float:
        """S_b = c² h0/2 [m²/s] driving the bias."""
        return C_LIGHT**2 * self.h0 / 2.0

    def random_walk_fm_psd(self) -> float:
        """S_d = c² 2π² h−2 [m²/s³] driving the drift."""
        return C_LIGHT**2 * 2.0 * np.pi**2 * self.hm2

    def flicker_blocks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(−1/τ_k, S_k = 2c²σ_k²/τ_k [m²/s³], stationary variance c²σ_k² [m²/s²]) per flicker state."""
        if not self.n_flicker:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        tk = np.asarray(self.flicker_taus, dtype=float)
        var = C_LIGHT**2 * self.flicker_var
        return -1.0 / tk, 2.0 * var / tk, np.full(len(tk), var)

    def model_allan_variance(self, tau: np.ndarray) -> np.ndarray:
        """Exact Allan variance of the finite-state model (white + random-walk FM + the Markov sum)."""
        out = allan_variance(self.h0, 0.0, self.hm2, tau)
        for tc in self.flicker_taus[: self.n_flicker]:
            out = out + markov_allan_variance(self.flicker_var, tc, tau)
        return out

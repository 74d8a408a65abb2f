"""Broadcast orbits of Galileo and BeiDou, the multi-system orbit source, and the signals of each system.

* :class:`GalileoEphemeris` -- Galileo OS SIS ICD 2.0 §5.1.1 (Table 60): the GPS algorithm with
  mu = 3.986004418e14 m^3/s^2, Omega_e = 7.2921151467e-5 rad/s; time GST, taken equal to GPST
  (the GGTO of a few ns is neglected; RINEX 3 gives the Galileo week aligned to the GPS week);
  T_GD = BGD(E1, E5b) of the I/NAV clock (§5.1.5).
* :class:`BeidouEphemeris` -- BDS-SIS-ICD-B1I 3.0 §5.2.4.12 (Table 5-11): mu = 3.986004418e14
  (CGCS2000), Omega_e = 7.292115e-5 rad/s; time BDT = GPST - 14 s (the record table holds BDT,
  the class converts); MEO/IGSO as GPS; **GEO** satellites (PRN 1-5, 59-63):
  Omega_k = Omega_0 + Omega_dot t_k - Omega_e t_oe (inertial node), the orbit point in that
  frame, then r = R_Z(Omega_e t_k) R_X(-5 deg) r_GK (and the derivative of this product for the
  velocity). T_GD = TGD1 (B1I; the broadcast clock refers to B3I).
* :class:`MultiEphemeris` -- ``state(sv, t)`` dispatched to one source per system letter
  (G, R, E, C), so SPP, the diagnostics and the tightly coupled filter take every system.
* Signals: :data:`FREQUENCIES` [Hz] per (system, band), :func:`glonass_frequency` (FDMA
  channels k = -7..+6: f1 = 1602 + 0.5625 k MHz, f2 = 1246 + 0.4375 k MHz, ICD 2008 §3.3.1.4),
  :data:`CODE_PAIRS`: the RINEX 3 codes of each system's first and second frequency in order of
  preference (ionosphere-free pairs) and of its single-frequency code.

Time is seconds since the GPS epoch on the GPS scale (``t_gps``) for every system's ``state``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from navsofe.gnss.ephemeris import BroadcastEphemeris, SatState, kepler_orbit

__all__ = ["multi_pseudoranges", "code_selection", "GalileoEphemeris", "BeidouEphemeris", "MultiEphemeris", "FREQUENCIES", "CODE_PAIRS", "SF_CODES",
           "glonass_frequency", "carrier_frequency", "BDT_OFFSET", "beidou_geo"]

MU_CGCS = 3.986004418e14
OMEGA_E_BDS = 7.292115e-5
MU_GAL = 3.986004418e14
OMEGA_E_GAL = 7.2921151467e-5
#: GPST - BDT [s] (BDT started at 2006-01-01 00:00:00 UTC, 14 leap seconds after GPST)
BDT_OFFSET = 14.0
#: F = -2 sqrt(mu) / c^2 for mu = 3.986004418e14 [s/m^0.5]
F_REL_CGCS = -4.442807309e-10

#: carrier frequencies [Hz] by (system, RINEX band)
FREQUENCIES = {
    ("G", "1"): 1575.42e6, ("G", "2"): 1227.60e6, ("G", "5"): 1176.45e6,
    ("E", "1"): 1575.42e6, ("E", "5"): 1176.45e6, ("E", "7"): 1207.14e6, ("E", "6"): 1278.75e6,
    ("C", "2"): 1561.098e6, ("C", "1"): 1575.42e6, ("C", "5"): 1176.45e6, ("C", "7"): 1207.14e6,
    ("C", "6"): 1268.52e6,
    ("J", "1"): 1575.42e6, ("J", "2"): 1227.60e6, ("J", "5"): 1176.45e6,
}
#: ionosphere-free pairs (first-frequency codes, second-frequency codes) per system
CODE_PAIRS = {
    "G": (["C1C", "C1W", "C1P", "P1", "C1"], ["C2L", "C2W", "C2S", "C2X", "P2", "C2"]),
    "E": (["C1C", "C1X", "C1B"], ["C5Q", "C5X", "C5I", "C7Q", "C7X", "C7I"]),
    "C": (["C2I", "C2X", "C1P", "C1X"], ["C7I", "C7X", "C5P", "C5X", "C6I"]),
    "R": (["C1C", "C1P"], ["C2C", "C2P"]),
}
#: single-frequency codes per system (first available)
SF_CODES = {"G": ["C1C", "C1", "P1", "C1W"], "E": ["C1C", "C1X", "C1B"], "C": ["C2I", "C7I", "C6I"],
            "R": ["C1C", "C1P"]}


def glonass_frequency(band: str, channel: ArrayLike) -> np.ndarray:
    """GLONASS FDMA carrier [Hz] of band "1" or "2" for frequency channel(s) k."""
    k = np.asarray(channel, dtype=float)
    if band == "1":
        return 1602.0e6 + 0.5625e6 * k
    if band == "2":
        return 1246.0e6 + 0.4375e6 * k
    raise ValueError(f"GLONASS band {band!r}: expected '1' or '2'")


def carrier_frequency(code: str, sv: str, channel: float | None = None) -> float:
    """Carrier frequency [Hz] of a RINEX 3 code ('C1C') for satellite ``sv`` (GLONASS: its channel)."""
    sys_, band = sv[0], code[1]
    if sys_ == "R":
        return float(glonass_frequency(band, np.nan if channel is None else channel))
    return FREQUENCIES.get((sys_, band), np.nan)


def beidou_geo(sv: ArrayLike) -> np.ndarray:
    """True for BeiDou GEO satellites (C01-C05, C59-C63)."""
    s = np.atleast_1d(np.asarray(sv).astype(str))
    prn = np.array([int(x[1:]) if x[0] == "C" else 0 for x in s])
    return np.array([x[0] == "C" for x in s]) & ((prn <= 5) | (prn >= 59)) & (prn > 0)


class GalileoEphemeris(BroadcastEphemeris):
    """Galileo broadcast orbits (module docstring) from a record table in the GPS layout."""

    mu = MU_GAL
    omega_e = OMEGA_E_GAL
    f_rel = F_REL_CGCS

    def __init__(self, nav: xr.Dataset, **kw):
        super().__init__(nav, **kw)
        # the I/NAV clock: an E1 user applies BGD(E5b/E1) (RINEX field 26, "IODC" in the layout)
        self.tgd = np.nan_to_num(np.asarray(nav["IODC"].values, dtype=float))


class BeidouEphemeris(BroadcastEphemeris):
    """BeiDou broadcast orbits, MEO/IGSO and GEO (module docstring); record times on BDT."""

    mu = MU_CGCS
    omega_e = OMEGA_E_BDS
    f_rel = F_REL_CGCS
    time_offset = BDT_OFFSET

    def _orbit(self, eph: dict, tk: np.ndarray, sv: np.ndarray):
        pos, vel, ek, edot = kepler_orbit(eph, tk, self.mu, self.omega_e)
        geo = beidou_geo(sv)
        if geo.any():
            sub = {k: v[geo] for k, v in eph.items()}
            tkg = tk[geo]
            # GEO: the node in the inertial frame of t_oe (Omega_e t_k not subtracted) ...
            sub["Omega0"] = sub["Omega0"] - self.omega_e * sub["Toe"]
            sub["Toe"] = np.zeros_like(sub["Toe"])
            p_gk, v_gk, ek_g, edot_g = kepler_orbit(sub, tkg, self.mu, 0.0)
            # ... then r = R_Z(Omega_e t_k) R_X(-5 deg) r_GK
            f = np.deg2rad(-5.0)
            cf, sf = np.cos(f), np.sin(f)
            rx = np.array([[1.0, 0.0, 0.0], [0.0, cf, sf], [0.0, -sf, cf]])
            q = p_gk @ rx.T
            qd = v_gk @ rx.T
            th = self.omega_e * tkg
            c, s = np.cos(th), np.sin(th)
            x = c * q[:, 0] + s * q[:, 1]
            y = -s * q[:, 0] + c * q[:, 1]
            vx = c * qd[:, 0] + s * qd[:, 1] + self.omega_e * (-s * q[:, 0] + c * q[:, 1])
            vy = -s * qd[:, 0] + c * qd[:, 1] + self.omega_e * (-c * q[:, 0] - s * q[:, 1])
            pos[geo] = np.stack([x, y, q[:, 2]], axis=1)
            vel[geo] = np.stack([vx, vy, qd[:, 2]], axis=1)
            ek[geo], edot[geo] = ek_g, edot_g
        return pos, vel, ek, edot


class MultiEphemeris:
    """One orbit source per system letter (``{"G": BroadcastEphemeris, "E": ..., "R": ...}``);
    :meth:`state` gives each satellite's state from its system's source (invalid if none)."""

    def __init__(self, sources: dict):
        self.sources = {k: v for k, v in sources.items() if v is not None}

    @classmethod
    def from_tables(cls, tables: dict[str, xr.Dataset]) -> MultiEphemeris:
        """From record tables per system (``G``/``E``/``C``: Keplerian; ``R``: GLONASS)."""
        from navsofe.gnss.glonass import GlonassEphemeris

        kinds = {"G": BroadcastEphemeris, "J": BroadcastEphemeris, "E": GalileoEphemeris, "C": BeidouEphemeris,
                 "R": GlonassEphemeris}
        return cls({k: kinds[k](v) for k, v in tables.items() if k in kinds and v is not None and v.sizes.get("record")})

    @property
    def satellites(self) -> list[str]:
        return sorted(s for src in self.sources.values() for s in src.satellites)

    @property
    def systems(self) -> str:
        return "".join(self.sources)

    def glonass_channel(self, sv: ArrayLike) -> np.ndarray:
        """Frequency channel of each GLONASS satellite (NaN for the others or when unknown)."""
        src = self.sources.get("R")
        s = np.atleast_1d(np.asarray(sv).astype(str))
        if src is None:
            return np.full(s.shape, np.nan)
        return np.array([src.channel(x) if x[0] == "R" else np.nan for x in s])

    def state(self, sv: ArrayLike, t_gps: ArrayLike) -> SatState:
        sv = np.atleast_1d(np.asarray(sv).astype(str))
        t = np.broadcast_to(np.atleast_1d(np.asarray(t_gps, dtype=float)), sv.shape)
        n = sv.size
        out = SatState(np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan),
                       np.full(n, np.nan), np.zeros(n, bool), np.full(n, -1))
        letters = np.array([x[:1] for x in sv])
        for k, src in self.sources.items():
            m = letters == k
            if not m.any():
                continue
            st = src.state(sv[m], t[m])
            for name in ("pos", "vel", "clock", "clock_rate", "tgd", "valid", "record"):
                getattr(out, name)[m] = getattr(st, name)
        return out


def multi_pseudoranges(obs: xr.Dataset, systems: str, dual_frequency: bool, channel_of=None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Code [m], Doppler [Hz], its wavelength [m] and the mask of the systems: :func:`code_selection`
    without the per-satellite gammas and C/N0."""
    pr, dop, lam, use, _, _ = code_selection(obs, systems, dual_frequency, channel_of)
    return pr, dop, lam, use


def code_selection(obs: xr.Dataset, systems: str, dual_frequency: bool, channel_of=None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Code [m], Doppler [Hz] and its wavelength [m] per (time, sv) for the satellites of ``systems``.

    Dual frequency: the ionosphere-free combination (gamma P1 - P2)/(gamma - 1),
    gamma = (f1/f2)^2, of the first available pair of :data:`CODE_PAIRS` (GLONASS: gamma = (9/7)^2
    for every channel); single frequency: the first of :data:`SF_CODES`. The Doppler is the one
    of the first-frequency code's band. ``channel_of(svs)`` gives GLONASS channels (their
    Doppler wavelength). Returns (pr, doppler, wavelength, mask of the selected systems,
    gamma per sv (NaN: single frequency or none), C/N0 [dB-Hz] of the first code per (time, sv)).
    """
    svs = [str(s) for s in obs["sv"].values]
    nt, ns = obs.sizes["time"], len(svs)
    pr = np.full((nt, ns), np.nan)
    dop = np.full((nt, ns), np.nan)
    lam = np.full(ns, np.nan)
    gam = np.full(ns, np.nan)
    cn0 = np.full((nt, ns), np.nan)
    chan = np.full(ns, np.nan) if channel_of is None else np.asarray(channel_of(svs), dtype=float)
    use = np.array([s[0] in systems for s in svs])

    def col(code: str, j: int) -> np.ndarray | None:
        if code not in obs:
            return None
        v = obs[code].isel(sv=j).values.astype(float)
        v = np.where(v == 0.0, np.nan, v)
        return v if np.isfinite(v).any() else None

    for j, sv in enumerate(svs):
        if not use[j]:
            continue
        sys_ = sv[0]
        first = None
        if dual_frequency and sys_ in CODE_PAIRS:
            for c1 in CODE_PAIRS[sys_][0]:
                p1 = col(c1, j)
                if p1 is None:
                    continue
                for c2 in CODE_PAIRS[sys_][1]:
                    p2 = col(c2, j)
                    if p2 is None:
                        continue
                    f1 = carrier_frequency(c1, sv, chan[j] if sys_ == "R" else 0.0)
                    f2 = carrier_frequency(c2, sv, chan[j] if sys_ == "R" else 0.0)
                    g = (9.0 / 7.0) ** 2 if sys_ == "R" else (f1 / f2) ** 2
                    pr[:, j] = (g * p1 - p2) / (g - 1.0)
                    gam[j] = g
                    first = c1
                    break
                if first:
                    break
        else:
            for c in SF_CODES.get(sys_, []):
                p = col(c, j)
                if p is not None:
                    pr[:, j], first = p, c
                    break
        if first is None:
            continue
        s_ = col("S" + first[1:], j)
        if s_ is not None:
            cn0[:, j] = s_
        d = col("D" + first[1:], j)
        if d is not None:
            dop[:, j] = d
            lam[j] = 299792458.0 / carrier_frequency(first, sv, chan[j])
    return pr, dop, lam, use, gam, cn0

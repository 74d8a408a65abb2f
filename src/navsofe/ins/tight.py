"""Tightly coupled aiding: raw pseudoranges and Doppler (u-blox RXM-RAWX) with receiver clock states.

Measurement models (Groves 2013 §9.4.1, §14.3.2; IS-GPS-200 §20.3.3.3.3 for the satellite clock):

* satellite states at transmission, t_tx = t_rx - rho_meas / c - dt_s (iterated), from the
  broadcast ephemeris (decoded LNAV, :class:`navsofe.gnss.ephemeris.BroadcastEphemeris`), then
  rotated into the ECEF frame of reception (Sagnac, :func:`navsofe.gnss.geometry.sagnac_rotate`);
* pseudorange, dual-frequency ionosphere-free C1C/C2L combination when both exist
  (rho_IF = (gamma rho_1 - rho_2)/(gamma - 1), gamma = (f1/f2)^2), else L1 C/A with the
  Klobuchar model when its coefficients are known, else L1 uncorrected (larger sigma):
      rho_hat = |r_s - r_hat_a| + c dt_r - c dt_s + T(el) (Saastamoinen + Niell),
  y = rho - rho_hat, H = [e^T, 0, -e^T [a x], 0 ..., -1 (clock bias), 0] with e the unit
  vector receiver -> satellite (ENU), a = C_b^n l the lever arm;
* Doppler as pseudorange rate, rho_dot = -lambda_1 D (u-blox: D positive approaching):
      rho_dot_hat = e . (v_s - v_hat_a) + c dt_r' - c dt_s' + Sagnac rate,
  H = [0, e^T, -e^T [b x], -e^T C_b^n [l x], 0 ..., 0, -1 (drift)], b = C_b^n (omega x l);
  v_s is rotated like r_s, which carries the Sagnac range-rate term of the satellite motion.

Measurement sigmas: code sigma^2 = a^2 + b^2 / sin^2(el) (times the ionosphere-free noise
factor when combining), Doppler sigma constant. Clock: b' = d + w_b, d' = w_d with the PSDs of
a TCXO (Brown & Hwang 2012 Table 9.1: h0 = 2e-19, h-2 = 2e-20; S_b = h0/2 c^2, S_d = 2 pi^2 h-2 c^2).

Initial position, velocity, heading and clock come from single-point positioning of the same
raw data (:func:`navsofe.gnss.spp.solve_epoch`), so no GNSS position solution is used.

Multi-GNSS (``settings.systems``, e.g. "GEC"; orbits of each system from
:class:`navsofe.gnss.systems.MultiEphemeris`): the receiver clock b is the first system's, and
each further system s has an inter-system bias state isb_s (random constant; the receiver's
time against that system's time, hardware delays included), so a code of system s reads
rho_hat = ... + b + isb_s and H has -1 in its isb_s column as well. Codes: the first
ionosphere-free pair of :data:`navsofe.gnss.systems.CODE_PAIRS` per satellite (GLONASS: gamma =
(9/7)^2 for every channel) with the noise factor sqrt(gamma^2 + 1)/(gamma - 1) of its own
gamma, or the single-frequency code; Doppler wavelengths per satellite (GLONASS: of its
frequency channel k, f1 = 1602 + 0.5625 k MHz). The SPP of the alignment solves one clock per
system; the initial isb_s is the median over its epochs of (clock_s - clock_1). GLONASS
inter-frequency code biases are not modelled.

Observation tables (:meth:`TightInput.from_table`): pseudoranges, range rates and satellite
states as a table gives them (:mod:`navsofe.io.observation_table`,
:class:`navsofe.gnss.given.GivenSatellites`), with the same clock and inter-system bias states.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from navsofe import earth, frames
from navsofe.analysis.evaluation import outage_mask
from navsofe.errors import UserError
from navsofe.frames import skew
from navsofe.gnss.atmosphere import tropo_delay
from navsofe.gnss.ephemeris import GAMMA_L1L2, BroadcastEphemeris, state_at_transmission
from navsofe.gnss.geometry import sagnac_rotate
from navsofe.gnss.spp import LAMBDA_L1
from navsofe.gnss.systems import MultiEphemeris, code_selection
from navsofe.gpstime import datetime64_to_gps_seconds, day_of_year
from navsofe.ins.navstate import antenna_position, antenna_velocity
from navsofe.ins.robust import robust_update
from navsofe.ins.settings import GnssSettings

__all__ = ["TightInput", "RawAiding"]

#: TCXO Allan-variance coefficients (Brown & Hwang 2012, Table 9.1)
TCXO_H0, TCXO_HM2 = 2e-19, 2e-20


@dataclass
class RawEpoch:
    t: float  # engine time [s]
    svs: np.ndarray
    pr: np.ndarray  # m
    rr: np.ndarray  # pseudorange rate [m/s] (NaN when no Doppler)
    pos_s: np.ndarray  # (n, 3) ECEF at transmission
    vel_s: np.ndarray
    clk_s: np.ndarray  # s
    clkr_s: np.ndarray  # s/s
    sigma_factor: float | np.ndarray = 1.0
    #: inter-system bias column of each satellite (-1: the first system, no bias)
    isb: np.ndarray | None = None
    #: Doppler wavelength [m] per satellite (None: GPS L1)
    wavelength: np.ndarray | None = None
    #: given code sigma [m] per satellite (NaN or None: the elevation model)
    sigma: np.ndarray | None = None


@dataclass
class TightInput:
    """Raw GNSS epochs prepared for the tightly coupled filter (module docstring)."""

    t_abs: np.ndarray
    epochs: list[RawEpoch]
    eph: BroadcastEphemeris | MultiEphemeris
    code_sigma: tuple[float, float]
    doppler_sigma: float
    elevation_mask: float
    clock_psd: tuple[float, float]
    combination: str
    gate: float | None = None
    use: np.ndarray | None = None
    spp: dict = field(default_factory=dict)
    clock_sigma0: tuple[float, float] = (30.0, 3.0)
    #: (mode, Huber k, p_fa) of navsofe.ins.robust
    gating: tuple = ("gate", 3.0, 1e-3)
    #: the systems after the first, one inter-system bias state each (module docstring)
    isb_systems: str = ""
    #: initial sigma of each inter-system bias [m]
    isb_sigma0: float = 10.0
    #: the system whose time the receiver clock state b refers to
    clock_system: str = "G"

    @property
    def clock_sigmas(self) -> tuple[float, ...]:
        """Initial sigmas of the clock states: bias [m], drift [m/s], each inter-system bias [m]."""
        return tuple(self.clock_sigma0) + (self.isb_sigma0,) * len(self.isb_systems)

    @classmethod
    def from_observations(cls, raw: xr.Dataset, ephemeris: xr.Dataset | dict, settings: GnssSettings) -> TightInput:
        """The GPS epochs of ``raw`` (RXM-RAWX layout: ``C1C`` [m], ``D1C`` [Hz], ``S1C`` [dB-Hz],
        optionally ``C2L``, over (time, sv)) with the satellite states at transmission from the
        broadcast ``ephemeris`` (record table); codes, sigmas and masks from ``settings``.
        With ``settings.systems`` other than "G", ``ephemeris`` is a dict of record tables per
        system letter and every listed system's codes are used (module docstring)."""
        g = settings
        if g.systems != "G":
            return cls._from_multi(raw, ephemeris, g)
        eph = BroadcastEphemeris(ephemeris)
        t_abs = datetime64_to_gps_seconds(raw["time"].values)
        svs_all = np.array([str(s) for s in raw["sv"].values])
        keep = np.array([s.startswith("G") and s in eph.satellites for s in svs_all])
        svs = svs_all[keep]
        c1 = raw["C1C"].values[:, keep]
        d1 = raw["D1C"].values[:, keep] if "D1C" in raw else np.full_like(c1, np.nan)
        c2 = raw["C2L"].values[:, keep] if "C2L" in raw else np.full_like(c1, np.nan)
        cn0 = raw["S1C"].values[:, keep]
        comb = g.code
        if comb == "iono-free" and np.isfinite(c2).any():
            pr = (GAMMA_L1L2 * c1 - c2) / (GAMMA_L1L2 - 1.0)
            factor = float(np.sqrt(GAMMA_L1L2**2 + 1) / (GAMMA_L1L2 - 1.0))
        else:
            pr, factor, comb = c1, 1.0, "L1"
        cn0_mask = g.cn0_mask
        epochs = []
        for k in range(len(t_abs)):
            m = np.isfinite(pr[k]) & (np.nan_to_num(cn0[k]) >= cn0_mask)
            if m.sum() == 0:
                epochs.append(RawEpoch(t_abs[k], svs[:0], np.zeros(0), np.zeros(0), np.zeros((0, 3)),
                                       np.zeros((0, 3)), np.zeros(0), np.zeros(0), factor))
                continue
            s, p = svs[m], pr[k, m]
            st, _ = state_at_transmission(eph, s, t_abs[k], p)
            ok = st.valid
            epochs.append(RawEpoch(t_abs[k], s[ok], p[ok], -LAMBDA_L1 * d1[k, m][ok], st.pos[ok], st.vel[ok],
                                   st.clock[ok], st.clock_rate[ok], factor))
        a, b = g.code_sigma
        psd = g.clock_psd
        if psd is None:
            psd = (TCXO_H0 / 2 * earth.C_LIGHT**2, 2 * np.pi**2 * TCXO_HM2 * earth.C_LIGHT**2)
        return cls(t_abs, epochs, eph, (float(a), float(b)), g.doppler_sigma, g.elevation_mask,
                   (float(psd[0]), float(psd[1])), comb, gate=g.gate,
                   gating=(g.gating, g.huber_k, g.p_fa))

    @classmethod
    def _from_multi(cls, raw: xr.Dataset, ephemeris: dict, g: GnssSettings) -> TightInput:
        tables = ephemeris if isinstance(ephemeris, dict) else {"G": ephemeris}
        eph = MultiEphemeris.from_tables({k: v for k, v in tables.items() if k in g.systems})
        t_abs = datetime64_to_gps_seconds(raw["time"].values)
        pr_all, dop, lam, use, gam, cn0 = code_selection(raw, g.systems, g.code == "iono-free", eph.glonass_channel)
        svs_all = np.array([str(s) for s in raw["sv"].values])
        have = set(eph.satellites)
        keep = use & np.array([s in have for s in svs_all])
        svs, pr, dop, lam, gam, cn0 = svs_all[keep], pr_all[:, keep], dop[:, keep], lam[keep], gam[keep], cn0[:, keep]
        comb = "iono-free" if np.isfinite(gam).any() else "L1"
        factor = np.where(np.isfinite(gam), np.sqrt(gam**2 + 1.0) / (gam - 1.0), 1.0)
        present = [c for c in "GREC" if c in g.systems and any(x[0] == c for x in svs)]
        if not present:
            raise UserError(f"tightly coupled: no {g.systems} satellite has both codes and an ephemeris")
        isb_sys = "".join(present[1:])
        col = np.array([isb_sys.find(x[0]) if x[0] in isb_sys else -1 for x in svs], dtype=int)
        epochs = []
        for k in range(len(t_abs)):
            m = np.isfinite(pr[k]) & (np.nan_to_num(cn0[k], nan=np.inf) >= g.cn0_mask)
            s, p = svs[m], pr[k, m]
            if m.sum():
                st, _ = state_at_transmission(eph, s, t_abs[k], p)
                ok = st.valid
            else:
                st, ok = None, np.zeros(0, bool)
            if not ok.any():
                epochs.append(RawEpoch(t_abs[k], svs[:0], np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
                                       np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, int), np.zeros(0)))
                continue
            wl = np.where(np.isfinite(lam[m]), lam[m], np.nan)[ok]
            epochs.append(RawEpoch(t_abs[k], s[ok], p[ok], -wl * dop[k, m][ok], st.pos[ok], st.vel[ok], st.clock[ok],
                                   st.clock_rate[ok], factor[m][ok], col[m][ok], wl))
        a, b = g.code_sigma
        psd = g.clock_psd
        if psd is None:
            psd = (TCXO_H0 / 2 * earth.C_LIGHT**2, 2 * np.pi**2 * TCXO_HM2 * earth.C_LIGHT**2)
        return cls(t_abs, epochs, eph, (float(a), float(b)), g.doppler_sigma, g.elevation_mask,
                   (float(psd[0]), float(psd[1])), comb, gate=g.gate, gating=(g.gating, g.huber_k, g.p_fa),
                   isb_systems=isb_sys, clock_system=present[0])

    @classmethod
    def from_table(cls, obs: xr.Dataset, settings: GnssSettings) -> TightInput:
        """The epochs of an observation table with given satellite states
        (:func:`navsofe.io.observation_table.read_observation_table`): its pseudoranges as given
        (no combination is formed), its range rates, its per-measurement sigma where given (else
        the elevation model), the satellites of ``settings.systems``, one inter-system bias
        state per further system present."""
        from navsofe.gnss.given import GivenSatellites

        g = settings
        eph = GivenSatellites(obs)
        t_abs = eph.t_rx
        svs_all = eph.sv
        keep = np.array([x[0] in g.systems for x in svs_all])
        svs = svs_all[keep]
        grid = {k: obs[k].transpose("time", "sv").values.astype(float)[:, keep] for k in
                ("pseudorange", "range_rate", "sigma", "cn0")}
        present = [c for c in "GRECJ" if c in g.systems and any(x[0] == c for x in svs)]
        if not present:
            raise UserError(f"tightly coupled: the observation table has no satellite of the systems {g.systems}")
        isb_sys = "".join(present[1:])
        col = np.array([isb_sys.find(x[0]) if x[0] in isb_sys else -1 for x in svs], dtype=int)
        epochs = []
        for k in range(len(t_abs)):
            m = np.isfinite(grid["pseudorange"][k]) & (np.nan_to_num(grid["cn0"][k], nan=np.inf) >= g.cn0_mask)
            s, p = svs[m], grid["pseudorange"][k, m]
            if not m.any():
                epochs.append(RawEpoch(t_abs[k], s, p, p, np.zeros((0, 3)), np.zeros((0, 3)), p, p))
                continue
            st, _ = state_at_transmission(eph, s, t_abs[k], p)
            ok = st.valid
            epochs.append(RawEpoch(t_abs[k], s[ok], p[ok], grid["range_rate"][k, m][ok], st.pos[ok], st.vel[ok],
                                   st.clock[ok], st.clock_rate[ok], np.ones(int(ok.sum())), col[m][ok], None,
                                   grid["sigma"][k, m][ok]))
        a, b = g.code_sigma
        psd = g.clock_psd
        if psd is None:
            psd = (TCXO_H0 / 2 * earth.C_LIGHT**2, 2 * np.pi**2 * TCXO_HM2 * earth.C_LIGHT**2)
        return cls(t_abs, epochs, eph, (float(a), float(b)), g.doppler_sigma, g.elevation_mask,
                   (float(psd[0]), float(psd[1])), "as given", gate=g.gate, gating=(g.gating, g.huber_k, g.p_fa),
                   isb_systems=isb_sys, clock_system=present[0])

    # -- single-point solution of the same raw data (for alignment and the initial clock) --------
    def spp_track(self, t_ref: float):
        """(t, lat, lon, alt, vel_enu, cov_pos, cov_vel) from SPP of each epoch (ellipsoidal heights)."""
        from navsofe.gnss.spp import SppOptions, solve_epoch

        opt = SppOptions(dual_frequency=True, elevation_mask=self.elevation_mask, raim=False, doppler=True,
                         ionosphere="none", apply_tgd=False, sigma_a=self.code_sigma[0], sigma_b=self.code_sigma[1])
        rows = []
        x0 = None
        first = self.clock_system
        isb_rows = []
        for ep in self.epochs:
            if len(ep.svs) < 4:
                continue
            lam = LAMBDA_L1 if ep.wavelength is None else ep.wavelength
            d = -ep.rr / lam
            sol = solve_epoch(ep.t, ep.svs, ep.pr, self.eph, opt, x0=x0, doppler=d,
                              wavelength=None if ep.wavelength is None else lam)
            if not sol.valid or sol.velocity is None:
                continue
            x0 = sol.x
            if self.isb_systems:
                clk = dict(zip(sol.clock_systems, sol.x[3:], strict=True))
                ref = clk.get(first, np.nan)
                isb_rows.append([clk.get(c, np.nan) - ref for c in self.isb_systems])
                if not np.isfinite(ref):
                    continue
            lat, lon, h = earth.ecef_to_geodetic(sol.x[:3])
            c_ne = frames.dcm_gps_from_nav(lat, lon)
            v = c_ne.T @ sol.velocity[:3]
            sig = max(sol.rms, 1.0) * np.array([sol.dop["hdop"] / np.sqrt(2)] * 2 + [sol.dop["vdop"]])
            rows.append((ep.t - t_ref, float(lat), float(lon), float(h), v, sig, sol.x[3], sol.velocity[3]))
        if len(rows) < 10:
            raise UserError("tightly coupled: fewer than 10 epochs with a single-point solution for the alignment")
        t = np.array([r[0] for r in rows])
        if self.isb_systems:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                self.spp["isb"] = np.nan_to_num(np.nanmedian(np.array(isb_rows), axis=0))
        self.spp |= {"t": t, "clock": np.array([r[6] for r in rows]), "drift": np.array([r[7] for r in rows]),
                    "lat": np.array([r[1] for r in rows]), "lon": np.array([r[2] for r in rows]),
                    "alt": np.array([r[3] for r in rows])}
        cov_p = np.array([np.diag(r[5] ** 2) for r in rows])
        vel = np.array([r[4] for r in rows])
        cov_v = np.tile(np.eye(3) * (2 * self.doppler_sigma) ** 2, (len(rows), 1, 1))
        return (t, self.spp["lat"], self.spp["lon"], self.spp["alt"], vel, cov_p, cov_v)

    def clock0(self, t: float) -> np.ndarray:
        """Clock bias [m] and drift [m/s] from the SPP at the epoch nearest t (engine time)."""
        i = int(np.argmin(np.abs(self.spp["t"] - t)))
        out = np.array([self.spp["clock"][i], self.spp["drift"][i]])
        if self.isb_systems:
            out = np.concatenate([out, self.spp["isb"]])
        return out

    def set_outages(self, outages: list, remove: bool = True, t_ref: float | None = None) -> None:
        t = self.t_abs - (self.t_abs[0] if t_ref is None else t_ref)
        self.use = np.ones(len(t), dtype=bool) if not outages or not remove else ~outage_mask(t, outages)

    def aiding(self, lever: np.ndarray, t_ref: float) -> RawAiding:
        return RawAiding(self, np.asarray(lever, dtype=float), t_ref)


@dataclass
class RawAiding:
    """The aiding source applying pseudorange and Doppler updates at each RAWX epoch."""

    inp: TightInput
    lever: np.ndarray
    t_ref: float
    _tt: np.ndarray | None = None

    def apply(self, eng, t: float) -> None:
        if self._tt is None:
            self._tt = self.inp.t_abs - self.t_ref
        i = int(np.searchsorted(self._tt, t - 1e-6))
        if i >= len(self._tt) or abs(self._tt[i] - t) > 1e-6 or not self.inp.use[i]:
            return
        ep = self.inp.epochs[i]
        if len(ep.svs) == 0:
            return
        nav = eng.nav
        lay = eng.layout
        n = lay.n
        ic = lay.clk.start
        lat_a, lon_a, alt_a = antenna_position(nav, self.lever)
        r_a = earth.geodetic_to_ecef(lat_a, lon_a, alt_a)
        c_ne = frames.dcm_gps_from_nav(lat_a, lon_a)  # ENU -> ECEF
        v_a = antenna_velocity(nav, self.lever, eng.omega_b)
        v_a_e = c_ne @ v_a
        rho0 = np.linalg.norm(ep.pos_s - r_a, axis=1)
        ps = sagnac_rotate(ep.pos_s, rho0 / earth.C_LIGHT)
        vs = sagnac_rotate(ep.vel_s, rho0 / earth.C_LIGHT)
        dr = ps - r_a
        rho = np.linalg.norm(dr, axis=1)
        e_ecef = dr / rho[:, None]
        e_n = e_ecef @ c_ne  # rows: e^T C_n^e -> ENU components
        el = np.arcsin(np.clip(e_n[:, 2], -1, 1))
        keep = el >= self.inp.elevation_mask
        if not np.any(keep):
            return
        trop = tropo_delay(el, lat_a, alt_a, day_of_year(ep.t))
        c_bn = nav.c_bn
        a = c_bn @ self.lever
        b = c_bn @ np.cross(eng.omega_b, self.lever)
        # pseudoranges
        pred = rho + nav.clk[0] - earth.C_LIGHT * ep.clk_s + trop
        if ep.isb is not None and len(nav.clk) > 2:  # inter-system biases (module docstring)
            pred = pred + np.where(ep.isb >= 0, nav.clk[2:][np.maximum(ep.isb, 0)], 0.0)
        y = ep.pr - pred
        sa, sb = self.inp.code_sigma
        sig2 = (sa**2 + sb**2 / np.sin(np.maximum(el, 0.05)) ** 2) * ep.sigma_factor**2
        if ep.sigma is not None:  # given per-measurement sigmas (observation tables)
            sig2 = np.where(np.isfinite(ep.sigma), np.nan_to_num(ep.sigma) ** 2, sig2)
        H = np.zeros((len(y), n))
        H[:, 0:3] = e_n
        H[:, 6:9] = -e_n @ skew(a)
        H[:, ic] = -1.0
        if ep.isb is not None and len(nav.clk) > 2:
            j = np.flatnonzero(ep.isb >= 0)
            H[j, ic + 2 + ep.isb[j]] = -1.0
        k = np.flatnonzero(keep)
        robust_update(eng, "pr", [str(s) for s in ep.svs[k]], H[k], y[k], np.diag(sig2[k]), self.inp.gate,
                      *self.inp.gating)
        # Doppler
        ok = keep & np.isfinite(ep.rr)
        if np.any(ok):
            # the rotated satellite velocity carries the Sagnac range-rate term of the satellite's
            # motion; the receiver-motion part, Omega/c (x_s v_y - y_s v_x), is < 1e-5 m/s here
            pred = np.einsum("ij,ij->i", e_ecef, vs - v_a_e) + nav.clk[1] - earth.C_LIGHT * ep.clkr_s
            y = ep.rr - pred
            H = np.zeros((len(y), n))
            H[:, 3:6] = e_n
            H[:, 6:9] = -e_n @ skew(b)
            H[:, 9:12] = -e_n @ c_bn @ skew(self.lever)
            H[:, ic + 1] = -1.0
            k = np.flatnonzero(ok)
            eng.update("doppler", [str(s) for s in ep.svs[k]], H[k], y[k],
                       np.eye(len(k)) * self.inp.doppler_sigma**2, self.inp.gate)

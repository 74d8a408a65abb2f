"""GPS single-point positioning (SPP) from code pseudoranges, with Doppler velocity.

Per epoch (receiver time tag t_r):

1. transmission time: ``t_sv = t_r - P/c`` (satellite time), satellite clock ``dt_s(t)`` from the
   ephemeris, ``t_tx = t_sv - dt_s`` (IS-GPS-200 §20.3.3.3.3.1); satellite position/velocity at
   ``t_tx`` (:mod:`navsofe.gnss.ephemeris`);
2. Earth rotation during the travel time: the satellite position is rotated into the ECEF frame
   of reception (:func:`navsofe.gnss.geometry.sagnac_rotate`);
3. model ``P = |r_s - r| + b - c dt_s (+ c T_GD single-frequency broadcast) + T + I``, with
   Saastamoinen/Niell troposphere T and, single-frequency, the Klobuchar ionosphere I;
   dual-frequency uses the ionosphere-free combination ``P_IF = (g P1 - P2)/(g - 1)``,
   ``g = (f1/f2)^2`` (IS-GPS-200 §20.3.3.3.3.3);
4. Gauss-Newton weighted least squares for (x, y, z, b) with ``sigma^2 = a^2 + b^2/sin^2(el)``
   elevation weights (RTKLIB manual eq E.6.24 form; off = equal weights);
5. RAIM-style fault exclusion (the GPSTk PRSolve scheme): when the post-fit RMS residual
   exceeds ``rms_limit`` the subsets with 1, 2, ... satellites removed are solved and the one
   with the smallest RMS under the limit is kept;
6. DOPs from the final geometry; Doppler velocity: ``-lambda D = u.(v_s - v) + d - c ddt_s``
   solved by least squares for (v, clock drift d) with the same satellites and weights; while the
   range-rate residual RMS exceeds ``doppler_rms_limit`` the worst satellite is dropped.

Output (:func:`solve_spp`) is an ``xarray.Dataset`` over ``time`` (GPST) with ``ecef_x``,
``ecef_y``, ``ecef_z`` [m], ``clock_bias`` [m], ``nsat``, ``gdop``, ``pdop``, ``hdop``,
``vdop``, ``tdop``, ``rms_residual`` [m], ``lat``/``lon`` [rad], ``height`` [m ellipsoidal],
``vel_x``/``vel_y``/``vel_z`` [m/s] and ``clock_drift`` [m/s] when Doppler is present,
``valid``, and per (time, sv) ``residual`` [m], ``used``, ``elevation`` [rad].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from navsofe.earth import C_LIGHT, ecef_to_geodetic
from navsofe.frames import dcm_nav_from_gps
from navsofe.gnss.atmosphere import klobuchar_delay, tropo_delay
from navsofe.gnss.ephemeris import (
    GAMMA_L1L2,
    BroadcastEphemeris,
    PreciseEphemeris,
    state_at_transmission,
)
from navsofe.gnss.fde import Fit, detect, exhaustive_exclusion, irls, iterative_exclusion
from navsofe.gnss.geometry import dops, line_of_sight, sagnac_rotate
from navsofe.gpstime import datetime64_to_gps_seconds, day_of_year

__all__ = ["SppOptions", "EpochSolution", "solve_epoch", "solve_spp", "select_pseudoranges",
           "F_L1", "F_L2", "LAMBDA_L1", "LAMBDA_L2"]

F_L1 = 1575.42e6
F_L2 = 1227.60e6
LAMBDA_L1 = C_LIGHT / F_L1
LAMBDA_L2 = C_LIGHT / F_L2

#: Code priorities (first available wins), RINEX 2 and RINEX 3 names
CODES_SF = ["C1", "P1", "C1C", "C1W", "C1P"]
CODES_DF_L1 = ["P1", "C1", "C1W", "C1P", "C1C"]
CODES_DF_L2 = ["P2", "C2", "C2W", "C2P", "C2L", "C2X", "C2S"]
DOPPLER_L1 = ["D1", "D1C", "D1W", "D1P"]


@dataclass
class SppOptions:
    """Settings of :func:`solve_spp` (SI units, angles in rad).

    Weighting: ``"elevation"`` sigma^2 = a^2 + b^2/sin^2(el); ``"cn0"`` sigma^2 = a^2 +
    b^2 10^((cn0_ref - C/N0)/10) (the "sigma-epsilon" form, Hartinger & Brunner 1999; a^2 + b^2
    at ``cn0_ref``); ``"sigma"`` the per-measurement sigma given to :func:`solve_epoch`;
    ``"none"`` equal weights. Fault detection and exclusion (:mod:`navsofe.gnss.fde`):
    ``fde`` = ``"iterative"`` (worst standardised residual out, re-solve, test again),
    ``"exhaustive"`` (PRSolve's subset search, at most ``max_subsets`` subset solutions) or
    ``"none"``; the test ``fde_test`` = ``"rms"`` (post-fit RMS > ``rms_limit``, PRSolve) or
    ``"chi2"`` (weighted sum of squares against the chi-square quantile at ``p_fa``);
    ``robust = True`` runs Huber IRLS (``huber_k``) before the test.
    """

    dual_frequency: bool = False
    elevation_mask: float = np.deg2rad(5.0)
    weighting: str = "elevation"  # "elevation", "cn0", "sigma" or "none"
    sigma_a: float = 0.3  # m, elevation-independent part of the code sigma
    sigma_b: float = 0.3  # m, part growing as 1/sin(el) (or with 10^(-C/N0/10))
    cn0_ref: float = 45.0  # dB-Hz, reference C/N0 of the "cn0" weighting
    troposphere: str = "saastamoinen"  # or "none"
    met: tuple[float, float, float] | None = None  # (deg C, hPa, % RH) at the receiver
    ionosphere: str = "klobuchar"  # or "none"; ignored in dual-frequency mode
    ion_alpha: np.ndarray | None = None
    ion_beta: np.ndarray | None = None
    raim: bool = True
    #: satellite systems to use (RINEX letters, e.g. "GREC"); "G" keeps the GPS code lists below
    systems: str = "G"
    fde: str = "iterative"  # "iterative", "exhaustive" or "none" (with raim = True)
    fde_test: str = "rms"  # "rms" or "chi2"
    p_fa: float = 1e-3
    max_subsets: int = 2000  # exhaustive search: subset solutions per epoch at most
    robust: bool = False  # Huber IRLS before the test
    huber_k: float = 1.5
    rms_limit: float = 6.5  # m
    max_reject: int = -1  # -1: no limit (but at least 5 satellites must remain for a check)
    max_iterations: int = 10
    convergence: float = 1e-4  # m
    apply_tgd: bool = True  # single-frequency broadcast: subtract T_GD from the L1 clock
    doppler: bool = True
    doppler_rms_limit: float = 0.2  # m/s, range-rate residual RMS above which the worst is dropped
    codes_sf: list[str] = field(default_factory=lambda: list(CODES_SF))
    codes_l1: list[str] = field(default_factory=lambda: list(CODES_DF_L1))
    codes_l2: list[str] = field(default_factory=lambda: list(CODES_DF_L2))


@dataclass
class EpochSolution:
    """One epoch's solution; ``x`` = (x, y, z, b) [m] (then one clock per further system of
    ``clock_systems``); per-satellite arrays follow ``svs``."""

    x: np.ndarray
    valid: bool
    svs: np.ndarray
    used: np.ndarray
    residual: np.ndarray
    elevation: np.ndarray
    rms: float
    dop: dict
    iterations: int
    velocity: np.ndarray | None = None  # (vx, vy, vz, clock drift m/s)
    clock_systems: str = "G"
    excluded: list[str] = field(default_factory=list)
    solves: int = 0


def select_pseudoranges(obs: xr.Dataset, options: SppOptions) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Code measurements per (time, sv) [m] -- ionosphere-free or single-frequency -- with Doppler [Hz].

    Returns (pr, doppler_l1, is_gps, svs). The code is chosen per satellite and epoch by the
    priority lists of ``options`` (e.g. P1 before C1 for dual frequency, as PRSolve's "WC").
    """
    svs = [str(s) for s in obs["sv"].values]
    nt, ns = obs.sizes["time"], len(svs)

    def pick(codes: list[str]) -> np.ndarray:
        out = np.full((nt, ns), np.nan)
        for c in codes:
            if c in obs:
                v = obs[c].transpose("time", "sv").values.astype(float)
                v = np.where(v == 0.0, np.nan, v)
                out = np.where(np.isfinite(out), out, v)
        return out

    if options.dual_frequency:
        p1, p2 = pick(options.codes_l1), pick(options.codes_l2)
        pr = (GAMMA_L1L2 * p1 - p2) / (GAMMA_L1L2 - 1.0)
    else:
        pr = pick(options.codes_sf)
    dop = pick(DOPPLER_L1)
    is_gps = np.array([s.startswith("G") for s in svs])
    return pr, dop, is_gps, svs


def measurement_weights(el: np.ndarray, options: SppOptions, cn0: np.ndarray | None = None,
                        sigma: np.ndarray | None = None) -> np.ndarray:
    """Weights 1/sigma^2 [1/m^2] of the code measurements by ``options.weighting`` (SppOptions)."""
    if options.weighting == "none":
        return np.ones_like(el)
    if options.weighting == "sigma":
        if sigma is None:
            raise ValueError("weighting 'sigma' needs the per-measurement sigma")
        return 1.0 / np.asarray(sigma, dtype=float) ** 2
    if options.weighting == "cn0":
        if cn0 is None:
            raise ValueError("weighting 'cn0' needs the C/N0 of each measurement")
        c = np.nan_to_num(np.asarray(cn0, dtype=float), nan=options.cn0_ref - 10.0)
        return 1.0 / (options.sigma_a**2 + options.sigma_b**2 * 10.0 ** ((options.cn0_ref - c) / 10.0))
    s = np.sin(np.clip(el, np.deg2rad(2.0), None))
    return 1.0 / (options.sigma_a**2 + options.sigma_b**2 / s**2)


@dataclass
class _Epoch:
    """What one epoch's model needs besides the state (all per measurement, already subset-free)."""

    t_rx: float
    pr: np.ndarray
    pos_s: np.ndarray
    corr: np.ndarray
    tgd_range: np.ndarray
    col: np.ndarray  # clock column of each measurement (0: the first system)
    ncl: int
    ion_ok: bool
    cn0: np.ndarray | None
    sigma: np.ndarray | None
    options: SppOptions


def _model(x, ep: _Epoch, sub, fac=None):
    """Pre-fit residuals, geometry matrix, elevation/azimuth, weights at state ``x`` (subset ``sub``)."""
    options = ep.options
    pr, pos_s = ep.pr[sub], ep.pos_s[sub]
    n = pr.size
    r = x[:3]
    tau = np.linalg.norm(pos_s - r, axis=1) / C_LIGHT
    rs = sagnac_rotate(pos_s, tau)
    los, rho = line_of_sight(r, rs)
    near_earth = bool(6.2e6 < np.linalg.norm(r) < 6.5e6)
    atmo = np.zeros(n)
    el = np.full(n, np.pi / 2)
    az = np.zeros(n)
    w = np.ones(n)
    if near_earth:  # elevation_azimuth(r, rs), with the one geodetic conversion of r
        lat, lon, h = ecef_to_geodetic(r)
        enu = np.einsum("...ij,...j->...i", dcm_nav_from_gps(lat, lon), los)
        el = np.arcsin(np.clip(enu[..., 2], -1.0, 1.0))
        az = np.mod(np.arctan2(enu[..., 0], enu[..., 1]), 2.0 * np.pi)
        if options.troposphere != "none":
            atmo += tropo_delay(el, float(lat), float(h), day_of_year(ep.t_rx), options.met)
        if ep.ion_ok:
            atmo += klobuchar_delay(options.ion_alpha, options.ion_beta, float(lat), float(lon), el, az, ep.t_rx)
        w = measurement_weights(el, options, None if ep.cn0 is None else ep.cn0[sub],
                                None if ep.sigma is None else ep.sigma[sub])
    if fac is not None:
        w = w * fac
    col = ep.col[sub]
    v = pr - (rho + x[3 + col] + atmo - ep.corr[sub] + ep.tgd_range[sub])
    g = np.zeros((n, 3 + ep.ncl))
    g[:, :3] = -los
    g[np.arange(n), 3 + col] = 1.0
    return v, g, el, az, w, near_earth


def _lsq(ep: _Epoch, sub, x0, fac=None) -> Fit:
    """Gauss-Newton on one satellite subset -> :class:`navsofe.gnss.fde.Fit` (extra: el, az, iterations)."""
    x = x0.copy()
    it = 0
    converged = False
    options = ep.options
    for it in range(1, options.max_iterations + 1):
        v, g, el, az, w, near_earth = _model(x, ep, sub, fac)
        try:
            dx = np.linalg.solve(g.T @ (g * w[:, None]), g.T @ (w * v))
        except np.linalg.LinAlgError:
            return Fit(sub, x, v, g, w, False, (el, az, it))
        x = x + dx
        if np.linalg.norm(dx) < options.convergence and near_earth:
            converged = True
            break
    v, g, el, az, w, _ = _model(x, ep, sub, fac)
    return Fit(sub, x, v, g, w, converged, (el, az, it))


def clock_columns(svs: np.ndarray) -> tuple[np.ndarray, str]:
    """Clock column per satellite (one receiver clock per system letter, in order of first
    appearance with GPS first) and the systems' letters."""
    letters = [s[:1] for s in np.asarray(svs).astype(str)]
    order = sorted(set(letters), key=lambda c: ("GRECJIS".find(c) if c in "GRECJIS" else 99, c))
    col = np.array([order.index(c) for c in letters], dtype=int)
    return col, "".join(order)


def solve_epoch(t_rx: float, svs: np.ndarray, pr: np.ndarray, source: BroadcastEphemeris | PreciseEphemeris,
                options: SppOptions, x0: np.ndarray | None = None, doppler: np.ndarray | None = None,
                tgd_source: BroadcastEphemeris | None = None, *, cn0: np.ndarray | None = None,
                sigma: np.ndarray | None = None, wavelength: np.ndarray | None = None) -> EpochSolution:
    """Solve one epoch by iterated weighted least squares (with fault detection if asked).

    Parameters
    ----------
    t_rx : float
        Receiver time tag [GPS s].
    svs : numpy.ndarray of str
        The satellites ("G05", ...).
    pr : numpy.ndarray
        Pseudoranges [m] per satellite.
    source : BroadcastEphemeris, PreciseEphemeris or MultiEphemeris
        The satellite orbits and clocks.
    options : SppOptions
        Settings.
    x0 : numpy.ndarray, optional
        Starting state (x, y, z, b, ...) [m] (default the Earth's centre).
    doppler : numpy.ndarray, optional
        Doppler [Hz] per satellite, for the velocity and clock drift.
    tgd_source : BroadcastEphemeris, optional
        Group delays when ``source`` is precise.
    cn0 : numpy.ndarray, optional
        C/N0 [dB-Hz] per satellite (``weighting = "cn0"``).
    sigma : numpy.ndarray, optional
        Pseudorange sigma [m] per satellite (``weighting = "sigma"``).
    wavelength : numpy.ndarray, optional
        Carrier wavelength [m] of each Doppler (default GPS L1).

    Returns
    -------
    EpochSolution
        x = (x, y, z, b_1, b_2, ...) [m], one receiver clock per system; residuals, elevations,
        DOPs, the satellites used.
    """
    svs = np.asarray(svs).astype(str)
    pr = np.asarray(pr, dtype=float)
    n_all = svs.size
    # transmission time and satellite states
    st, t_sv = state_at_transmission(source, svs, t_rx, pr)
    ok = st.valid & np.isfinite(pr)
    col = np.zeros(n_all, dtype=int)
    col[ok], systems = clock_columns(svs[ok])
    ncl = max(len(systems), 1)
    if x0 is None:
        x0 = np.zeros(3 + ncl)
    else:
        x0 = np.asarray(x0, dtype=float)
        if len(x0) != 3 + ncl:  # another set of systems than the previous epoch's
            x0 = np.concatenate([x0[:3], np.full(ncl, x0[3] if len(x0) > 3 else 0.0)])
    corr = C_LIGHT * st.clock
    tgd_range = np.zeros(n_all)
    if not options.dual_frequency and options.apply_tgd:
        tsrc = tgd_source if tgd_source is not None else (source if not isinstance(source, PreciseEphemeris) else None)
        if tsrc is not None:
            tgd = tsrc.state(svs, t_sv).tgd
            tgd_range = C_LIGHT * np.nan_to_num(tgd)  # (dt_sv)_L1 = dt_sv - T_GD (§20.3.3.3.3.2)
    ion_ok = (not options.dual_frequency and options.ionosphere != "none"
              and options.ion_alpha is not None and options.ion_beta is not None)
    ep = _Epoch(t_rx, pr, st.pos, corr, tgd_range, col, ncl, ion_ok,
                None if cn0 is None else np.asarray(cn0, dtype=float),
                None if sigma is None else np.asarray(sigma, dtype=float), options)
    idx = np.nonzero(ok)[0]
    empty = EpochSolution(np.full(3 + ncl, np.nan), False, svs, np.zeros(n_all, bool), np.full(n_all, np.nan),
                          np.full(n_all, np.nan), np.nan, dops(np.zeros((0, 3))), 0, clock_systems=systems)
    if idx.size < 3 + ncl:
        return empty

    def run(sub: np.ndarray, start: np.ndarray, fac=None) -> Fit:
        return _lsq(ep, sub, start, fac)

    # first pass with all satellites, then the elevation mask, then fault detection and exclusion
    fit = run(idx, x0)
    if not fit.converged and np.linalg.norm(x0) > 0:
        fit = run(idx, np.zeros(3 + ncl))
    if options.elevation_mask > 0 and fit.converged:
        keep = fit.extra[0] >= options.elevation_mask
        if keep.sum() >= 3 + ncl and not keep.all():
            idx = idx[keep]
            fit = run(idx, fit.x)
    if idx.size < 3 + ncl or not fit.converged:
        return empty
    if options.robust:
        sub = fit.subset

        def weighted(fac, start):
            return run(sub, start, fac)

        fit, _ = irls(weighted, fit, k=options.huber_k)
        if not fit.converged:
            return empty
    solves = 0
    excluded: list[int] = []
    passed = True
    if options.raim and options.fde != "none":
        if options.fde == "exhaustive":
            if detect(fit, options.fde_test, p_fa=options.p_fa, rms_limit=options.rms_limit):
                r = exhaustive_exclusion(run, fit, rms_limit=options.rms_limit, max_reject=options.max_reject,
                                         min_remaining=4 + ncl, max_subsets=options.max_subsets,
                                         test=options.fde_test, p_fa=options.p_fa)
                fit, excluded, passed, solves = r.fit, r.excluded, r.passed, r.solves
        elif options.fde == "iterative":
            r = iterative_exclusion(run, fit, test=options.fde_test, p_fa=options.p_fa, rms_limit=options.rms_limit,
                                    max_exclusions=options.max_reject)
            fit, excluded, passed, solves = r.fit, r.excluded, r.passed, r.solves
        else:
            raise ValueError(f"unknown fde {options.fde!r} (expected 'iterative', 'exhaustive' or 'none')")
    idx, x = fit.subset, fit.x
    it = fit.extra[2]
    rms = fit.rms
    valid = fit.converged and (not options.raim or options.fde == "none" or passed or idx.size <= 3 + ncl)
    used = np.zeros(n_all, bool)
    used[idx] = True
    # residuals / elevations for all satellites with states, at the final solution
    residual = np.full(n_all, np.nan)
    elev = np.full(n_all, np.nan)
    allidx = np.nonzero(ok)[0]
    vf, _, elf, _, _, _ = _model(x, ep, allidx)
    residual[allidx] = vf
    elev[allidx] = elf
    r = x[:3]
    tau = np.linalg.norm(st.pos[idx] - r, axis=1) / C_LIGHT
    rs = sagnac_rotate(st.pos[idx], tau)
    los, _ = line_of_sight(r, rs)
    w = fit.w
    dop = dops(los, r) if ncl == 1 else _multi_dops(fit.G, r)
    sol = EpochSolution(x, bool(valid), svs, used, residual, elev, rms, dop, it, clock_systems=systems,
                        excluded=[str(svs[i]) for i in excluded], solves=solves)
    if options.doppler and doppler is not None:
        d = np.asarray(doppler, dtype=float)[idx]
        fin = np.isfinite(d)
        if fin.sum() >= 4:
            vs = sagnac_rotate(st.vel[idx], tau)[fin]
            u = los[fin]
            lam = LAMBDA_L1 if wavelength is None else np.asarray(wavelength, dtype=float)[idx][fin]
            rr = -lam * d[fin]
            model_sat = np.einsum("ij,ij->i", u, vs) - C_LIGHT * st.clock_rate[idx][fin]
            g = np.hstack([-u, np.ones((fin.sum(), 1))])
            ww = w[fin]
            y = rr - model_sat
            keep = np.ones(y.size, bool)
            while True:  # outlier rejection on the range-rate residuals (largest first)
                gk, wk, yk = g[keep], ww[keep], y[keep]
                try:
                    vel = np.linalg.solve(gk.T @ (gk * wk[:, None]), gk.T @ (wk * yk))
                except np.linalg.LinAlgError:
                    vel = None
                    break
                res = y - g @ vel
                if keep.sum() <= 5 or np.sqrt(np.mean(res[keep] ** 2)) <= options.doppler_rms_limit:
                    break
                worst = np.argmax(np.where(keep, np.abs(res), -1.0))
                keep[worst] = False
            sol.velocity = vel
    return sol


def _multi_dops(g: np.ndarray, r: np.ndarray) -> dict:
    """DOPs with one clock per system: Q = (G^T G)^-1; TDOP of the first system's clock."""
    out = dict.fromkeys(("gdop", "pdop", "hdop", "vdop", "tdop"), np.nan)
    try:
        q = np.linalg.inv(g.T @ g)
    except np.linalg.LinAlgError:
        return out
    lat, lon, _ = ecef_to_geodetic(r)
    c = dcm_nav_from_gps(lat, lon)
    qn = c @ q[:3, :3] @ c.T
    out.update(gdop=float(np.sqrt(np.trace(q))), pdop=float(np.sqrt(np.trace(q[:3, :3]))), tdop=float(np.sqrt(q[3, 3])),
               hdop=float(np.sqrt(qn[0, 0] + qn[1, 1])), vdop=float(np.sqrt(qn[2, 2])))
    return out


def solve_spp(obs: xr.Dataset, source: BroadcastEphemeris | PreciseEphemeris, options: SppOptions | None = None,
              *, tgd_source: BroadcastEphemeris | None = None) -> xr.Dataset:
    """Single-point positioning for every epoch of a RINEX observation Dataset.

    Parameters
    ----------
    obs : xarray.Dataset
        Observations of :func:`navsofe.io.read_rinex_obs` (time, sv).
    source : BroadcastEphemeris, PreciseEphemeris or MultiEphemeris
        The satellite orbits and clocks.
    options : SppOptions, optional
        Codes, models, weighting, mask and fault detection (default :class:`SppOptions`).
    tgd_source : BroadcastEphemeris, optional
        Where the group delays come from when ``source`` is precise.

    Returns
    -------
    xarray.Dataset
        Over ``time``: ECEF position [m], geodetic position [rad, m], receiver clock(s) [m],
        velocity [m/s] and clock drift when Doppler is used, DOPs, residuals [m] over (time, sv);
        ``attrs`` record the settings (module docstring).
    """
    options = options or SppOptions()
    lam = None
    if options.systems == "G":
        pr, dop_hz, is_gps, svs = select_pseudoranges(obs, options)
    else:
        from navsofe.gnss.systems import multi_pseudoranges

        svs = [str(s) for s in obs["sv"].values]
        pr, dop_hz, lam, is_gps = multi_pseudoranges(obs, options.systems, options.dual_frequency,
                                                     getattr(source, "glonass_channel", None))
    t = datetime64_to_gps_seconds(obs["time"].values)
    svs_arr = np.array(svs)
    nt, ns = pr.shape
    out = {k: np.full(nt, np.nan) for k in ("ecef_x", "ecef_y", "ecef_z", "clock_bias", "gdop", "pdop", "hdop",
                                            "vdop", "tdop", "rms_residual", "vel_x", "vel_y", "vel_z", "clock_drift")}
    nsat = np.zeros(nt, int)
    valid = np.zeros(nt, bool)
    resid = np.full((nt, ns), np.nan)
    used = np.zeros((nt, ns), bool)
    elev = np.full((nt, ns), np.nan)
    x_prev = None
    sys_clock = np.full((nt, len(options.systems)), np.nan)
    cn0 = None
    if options.weighting == "cn0":
        name = next((c for c in ("S1", "S1C", "S1W", "S1P") if c in obs), None)
        if name is None:
            raise ValueError("weighting 'cn0' needs a C/N0 observation (S1 or S1C)")
        cn0 = obs[name].transpose("time", "sv").values.astype(float)
    for k in range(nt):
        m = is_gps & np.isfinite(pr[k])
        if m.sum() < 4:
            continue
        sol = solve_epoch(t[k], svs_arr[m], pr[k, m], source, options, x0=x_prev,
                          doppler=dop_hz[k, m], tgd_source=tgd_source, cn0=None if cn0 is None else cn0[k, m],
                          wavelength=None if lam is None else lam[m])
        if not np.all(np.isfinite(sol.x)):
            continue
        cols = np.nonzero(m)[0]
        resid[k, cols] = sol.residual
        used[k, cols] = sol.used
        elev[k, cols] = sol.elevation
        out["ecef_x"][k], out["ecef_y"][k], out["ecef_z"][k], out["clock_bias"][k] = sol.x[:4]
        for j, c in enumerate(sol.clock_systems):
            if c in options.systems and options.systems != "G":
                sys_clock[k, options.systems.index(c)] = sol.x[3 + j]
        for key in ("gdop", "pdop", "hdop", "vdop", "tdop"):
            out[key][k] = sol.dop[key]
        out["rms_residual"][k] = sol.rms
        nsat[k] = int(sol.used.sum())
        valid[k] = sol.valid
        if sol.velocity is not None:
            out["vel_x"][k], out["vel_y"][k], out["vel_z"][k], out["clock_drift"][k] = sol.velocity
        if sol.valid:
            x_prev = sol.x
    ds = xr.Dataset(coords={"time": obs["time"].values, "sv": svs})
    units = {"ecef_x": "m", "ecef_y": "m", "ecef_z": "m", "clock_bias": "m", "gdop": "1", "pdop": "1",
             "hdop": "1", "vdop": "1", "tdop": "1", "rms_residual": "m", "vel_x": "m/s", "vel_y": "m/s",
             "vel_z": "m/s", "clock_drift": "m/s"}
    longn = {"clock_bias": "receiver clock bias times c", "clock_drift": "receiver clock drift times c",
             "rms_residual": "post-fit RMS pseudorange residual"}
    for key, val in out.items():
        if key.startswith("vel") or key == "clock_drift":
            if not np.isfinite(val).any():
                continue
        ds[key] = ("time", val, {"units": units[key], **({"long_name": longn[key]} if key in longn else {})})
    pos = np.stack([out["ecef_x"], out["ecef_y"], out["ecef_z"]], axis=-1)
    lat, lon, h = ecef_to_geodetic(np.nan_to_num(pos, nan=1.0))
    bad = ~np.isfinite(pos).all(axis=1)
    ds["lat"] = ("time", np.where(bad, np.nan, lat), {"units": "rad", "long_name": "geodetic latitude (WGS-84)"})
    ds["lon"] = ("time", np.where(bad, np.nan, lon), {"units": "rad", "long_name": "longitude (WGS-84)"})
    ds["height"] = ("time", np.where(bad, np.nan, h), {"units": "m", "long_name": "ellipsoidal height (WGS-84)"})
    ds["nsat"] = ("time", nsat, {"units": "1", "long_name": "satellites used"})
    ds["valid"] = ("time", valid.astype(np.int8), {"units": "1", "long_name": "1 = converged and passed RAIM"})
    ds["residual"] = (("time", "sv"), resid, {"units": "m", "long_name": "post-fit pseudorange residual"})
    ds["used"] = (("time", "sv"), used.astype(np.int8), {"units": "1"})
    ds["elevation"] = (("time", "sv"), elev, {"units": "rad"})
    if options.systems != "G":
        ds = ds.assign_coords(system=list(options.systems))
        ds["system_clock"] = (("time", "system"), sys_clock,
                              {"units": "m", "long_name": "receiver clock bias times c against each system's time "
                                                          "(clock_bias is the first system's)"})
    ds["time"].attrs.update(time_system="GPS", long_name="receiver time tag")
    ds.attrs.update(
        title="navsofe single-point positioning",
        time_system="GPS",
        frame="WGS-84 ECEF",
        dual_frequency=int(options.dual_frequency),
        orbit_source=type(source).__name__,
        elevation_mask_deg=float(np.rad2deg(options.elevation_mask)),
        weighting=options.weighting,
        troposphere=options.troposphere,
        ionosphere="ionosphere-free" if options.dual_frequency else (
            "klobuchar" if options.ion_alpha is not None and options.ionosphere != "none" else "none"),
        raim=int(options.raim),
        rms_limit_m=options.rms_limit,
        fde=options.fde if options.raim else "none",
        fde_test=options.fde_test,
        systems=options.systems,
    )
    if "file" in obs.attrs:
        ds.attrs["observation_file"] = str(obs.attrs["file"])
    return ds

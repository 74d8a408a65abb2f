"""Pseudorange diagnostics: what the seed's Chapter V needed (its Figure 5.1, §5.2).

For a receiver at a known position (a surveyed static point, or a reference trajectory such as
an RTK solution), every pseudorange is compared with the modelled geometric range:

    r_i(t) = P_i(t) - rho_i(t) + c dt_s,i(t) - T_i(t) [- I_i(t) - c T_GD,i]  -  b(t)

with rho_i the Sagnac-corrected geometric range to the satellite at its transmission time
(:mod:`navsofe.gnss.spp` conventions), c dt_s the satellite clock (with relativistic term), T the
troposphere, I the Klobuchar ionosphere and T_GD for single-frequency broadcast users, and b(t)
the common receiver clock estimated at each epoch as the median over the satellites (robust to a
faulty one). What is left per satellite is what the seed saw in Figure 5.1: a bias, a drift and
slow variations (residual ionosphere/troposphere, orbit and satellite clock errors, multipath).

Provided per satellite: least-squares ``bias`` + ``drift`` fits (per continuous arc: the fit is
over the whole pass), their post-fit RMS, robust ``outlier`` flags (|detrended residual| >
``k_outlier`` x 1.4826 MAD), ``cycle_slip`` flags from the loss-of-lock indicator and jumps of
the geometry-free phase (dual frequency) or code-minus-carrier (single frequency) combinations,
and one **time-tag offset** estimate: a receiver time tag late by dt makes the modelled range too
long by rho_dot dt, so after removing the common clock the residuals follow
-(rho_dot_i - mean rho_dot) dt; dt is the least-squares slope over all satellites and epochs.

Multi-GNSS (``options.systems`` other than "G", orbits from
:class:`navsofe.gnss.systems.MultiEphemeris`): the codes of
:func:`navsofe.gnss.systems.code_selection` (ionosphere-free pairs per system, GLONASS with its
frequency channels), and one common clock per system and epoch (the median over that
system's satellites), since each system's time and receiver delays differ; ``system_clock``
holds them. Cycle slips of non-GPS satellites come from the loss-of-lock indicator only.
"""

from __future__ import annotations

import warnings

import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

from navsofe.earth import C_LIGHT, ecef_to_geodetic
from navsofe.gnss.atmosphere import klobuchar_delay, tropo_delay
from navsofe.gnss.ephemeris import BroadcastEphemeris, PreciseEphemeris, state_at_transmission
from navsofe.gnss.geometry import elevation_azimuth, line_of_sight, sagnac_rotate
from navsofe.gnss.spp import LAMBDA_L1, LAMBDA_L2, SppOptions, select_pseudoranges
from navsofe.gpstime import datetime64_to_gps_seconds, day_of_year

__all__ = ["pseudorange_diagnostics", "detect_cycle_slips", "estimate_time_tag_offset"]


def detect_cycle_slips(obs: xr.Dataset, *, dual_frequency: bool, gf_threshold: float = 0.15,
                       cmc_threshold: float = 10.0) -> np.ndarray:
    """Cycle-slip flags (time, sv) from LLI bit 0 and jumps of a carrier-phase combination.

    Dual frequency: the geometry-free combination L1 lambda1 - L2 lambda2 [m] changes only with the
    ionosphere; a jump of its epoch difference beyond ``gf_threshold`` [m] (after removing the
    median rate of the arc) flags a slip. Single frequency: code minus carrier P1 - lambda1 L1
    [m] (twice the ionosphere + code noise); jumps beyond ``cmc_threshold`` [m]. Phase gaps count
    as slips too (the arc restarts).
    """
    nt, ns = obs.sizes["time"], obs.sizes["sv"]
    flags = np.zeros((nt, ns), bool)
    for name in ("L1lli", "L1Clli"):
        if name in obs:
            lli = np.nan_to_num(obs[name].transpose("time", "sv").values)
            flags |= (lli.astype(int) & 1) == 1
    l1 = next((obs[n].transpose("time", "sv").values for n in ("L1", "L1C") if n in obs), None)
    if l1 is None:
        return flags
    if dual_frequency:
        l2 = next((obs[n].transpose("time", "sv").values for n in ("L2", "L2W", "L2L", "L2C") if n in obs), None)
        if l2 is None:
            return flags
        comb = l1 * LAMBDA_L1 - l2 * LAMBDA_L2
        thr = gf_threshold
    else:
        pr = next((obs[n].transpose("time", "sv").values for n in ("C1", "C1C", "P1") if n in obs), None)
        if pr is None:
            return flags
        comb = pr - l1 * LAMBDA_L1
        thr = cmc_threshold
    comb = np.where(comb == 0.0, np.nan, comb)
    for j in range(ns):
        c = comb[:, j]
        ok = np.isfinite(c)
        idx = np.nonzero(ok)[0]
        if idx.size < 3:
            continue
        # a gap in the phase restarts the arc
        gaps = idx[1:][np.diff(idx) > 1]
        flags[gaps, j] = True
        d = np.diff(c[idx])
        rate = np.median(d)
        jump = np.abs(d - rate) > thr
        flags[idx[1:][jump], j] = True
    return flags


def estimate_time_tag_offset(residual: np.ndarray, range_rate: np.ndarray) -> tuple[float, float]:
    """Least-squares time-tag offset dt [s] and its sigma from clock-free residuals (time, sv).

    Model: r_i(t) - mean_i r(t) = -(rho_dot_i(t) - mean_i rho_dot(t)) dt + bias_i + noise, with the
    per-satellite biases removed first. Positive dt: the time tags are late.
    """
    r = np.array(residual, dtype=float)
    rd = np.array(range_rate, dtype=float)
    ok = np.isfinite(r) & np.isfinite(rd)
    r[~ok] = np.nan
    rd[~ok] = np.nan
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows/columns
        r = r - np.nanmean(r, axis=1, keepdims=True)
        x = -(rd - np.nanmean(rd, axis=1, keepdims=True))
        r = r - np.nanmean(r, axis=0, keepdims=True)  # per-satellite bias
        x = x - np.nanmean(x, axis=0, keepdims=True)
    m = np.isfinite(r) & np.isfinite(x)
    if m.sum() < 3:
        return np.nan, np.nan
    xx, yy = x[m], r[m]
    sxx = float(xx @ xx)
    if sxx <= 0:
        return np.nan, np.nan
    dt = float(xx @ yy) / sxx
    res = yy - dt * xx
    sigma = float(np.sqrt(res @ res / max(m.sum() - 1, 1) / sxx))
    return dt, sigma


def pseudorange_diagnostics(obs: xr.Dataset, source: BroadcastEphemeris | PreciseEphemeris,
                            receiver_position: ArrayLike, *, options: SppOptions | None = None,
                            apply_models: bool = True, k_outlier: float = 5.0,
                            tgd_source: BroadcastEphemeris | None = None) -> xr.Dataset:
    """Per-satellite pseudorange residuals against a known receiver position.

    Parameters
    ----------
    obs : xarray.Dataset
        Observations of :func:`navsofe.io.read_rinex_obs`.
    source : BroadcastEphemeris or PreciseEphemeris
        The satellite orbits and clocks.
    receiver_position : array_like
        ECEF [m], (3,) for a static receiver or (ntime, 3).
    options : SppOptions, optional
        The code (``dual_frequency``), troposphere/ionosphere models and elevation mask
        (default 0: keep every satellite).
    apply_models : bool
        False gives the raw pseudorange-minus-range of the seed's Figure 5.1 (only the
        satellite clock is applied).
    k_outlier : float
        Outlier threshold [sigma of the detrended residual].
    tgd_source : BroadcastEphemeris, optional
        Group delays when ``source`` is precise.

    Returns
    -------
    xarray.Dataset
        Over (``time``, ``sv``): ``residual`` [m] (common clock removed), ``residual_detrended``
        [m], ``fit`` [m], ``range_rate`` [m/s], ``elevation`` [rad], ``outlier``, ``cycle_slip``;
        over ``sv``: ``bias`` [m], ``drift`` [m/s], ``fit_rms`` [m], ``n_obs``; over ``time``:
        ``clock`` [m]; ``attrs``: ``time_tag_offset`` and ``time_tag_offset_sigma`` [s].
    """
    opts = options or SppOptions(elevation_mask=0.0)
    multi = opts.systems != "G"
    if multi:
        from navsofe.gnss.systems import multi_pseudoranges

        svs = [str(s) for s in obs["sv"].values]
        pr, _, _, is_gps = multi_pseudoranges(obs, opts.systems, opts.dual_frequency,
                                              getattr(source, "glonass_channel", None))
    else:
        pr, _, is_gps, svs = select_pseudoranges(obs, opts)
    t = datetime64_to_gps_seconds(obs["time"].values)
    nt, ns = pr.shape
    rx = np.asarray(receiver_position, dtype=float)
    rx = np.broadcast_to(rx if rx.ndim == 2 else rx[None, :], (nt, 3))
    resid_raw = np.full((nt, ns), np.nan)
    rdot = np.full((nt, ns), np.nan)
    elev = np.full((nt, ns), np.nan)
    ion_ok = (apply_models and not opts.dual_frequency and opts.ionosphere != "none"
              and opts.ion_alpha is not None and opts.ion_beta is not None)
    tsrc = tgd_source if tgd_source is not None else (source if isinstance(source, BroadcastEphemeris) else None)
    svs_arr = np.array(svs)
    for k in range(nt):
        m = is_gps & np.isfinite(pr[k])
        if not m.any():
            continue
        s, p = svs_arr[m], pr[k, m]
        st, t_sv = state_at_transmission(source, s, t[k], p)
        r = rx[k]
        tau = np.linalg.norm(st.pos - r, axis=1) / C_LIGHT
        rs = sagnac_rotate(st.pos, tau)
        vs = sagnac_rotate(st.vel, tau)
        los, rho = line_of_sight(r, rs)
        el, az = elevation_azimuth(r, rs)
        v = p - rho + C_LIGHT * st.clock
        if apply_models:
            lat, lon, h = ecef_to_geodetic(r)
            if opts.troposphere != "none":
                v -= tropo_delay(el, float(lat), float(h), day_of_year(t[k]), opts.met)
            if ion_ok:
                v -= klobuchar_delay(opts.ion_alpha, opts.ion_beta, float(lat), float(lon), el, az, t[k])
        if not opts.dual_frequency and opts.apply_tgd and tsrc is not None:
            v -= C_LIGHT * np.nan_to_num(tsrc.state(s, t_sv).tgd)
        keep = st.valid & (el >= opts.elevation_mask)
        cols = np.nonzero(m)[0]
        resid_raw[k, cols] = np.where(keep, v, np.nan)
        rdot[k, cols] = np.where(keep, np.einsum("ij,ij->i", los, vs), np.nan)
        elev[k, cols] = el
    letters = np.array([x[:1] for x in svs])
    systems = [c for c in "GRECJ" if c in opts.systems] if multi else ["G"]
    sys_clock = np.full((nt, len(systems)), np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        if multi:  # one common clock per system (module docstring)
            resid = np.full_like(resid_raw, np.nan)
            for j, c in enumerate(systems):
                m = letters == c
                if m.any():
                    sys_clock[:, j] = np.nanmedian(resid_raw[:, m], axis=1)
                    resid[:, m] = resid_raw[:, m] - sys_clock[:, j][:, None]
            clock = sys_clock[:, 0]
        else:
            clock = np.nanmedian(resid_raw, axis=1)
            resid = resid_raw - clock[:, None]
    # per-satellite bias + drift fits (time relative to the first epoch)
    tt = t - t[0]
    bias = np.full(ns, np.nan)
    drift = np.full(ns, np.nan)
    fit_rms = np.full(ns, np.nan)
    n_obs = np.zeros(ns, int)
    fit = np.full((nt, ns), np.nan)
    outlier = np.zeros((nt, ns), bool)
    for j in range(ns):
        ok = np.isfinite(resid[:, j])
        n_obs[j] = int(ok.sum())
        if ok.sum() < 3:
            continue
        a = np.vstack([np.ones(ok.sum()), tt[ok]]).T
        y = resid[ok, j]
        good = np.ones(y.size, bool)
        for _ in range(3):  # fit, flag outliers, refit without them
            coef, *_ = np.linalg.lstsq(a[good], y[good], rcond=None)
            e = y - a @ coef
            mad = 1.4826 * np.median(np.abs(e[good] - np.median(e[good])))
            new = np.abs(e) <= k_outlier * max(mad, 1e-3)
            if np.array_equal(new, good) or new.sum() < 3:
                break
            good = new
        bias[j], drift[j] = coef
        fit[ok, j] = a @ coef
        fit_rms[j] = float(np.sqrt(np.mean((y - a @ coef)[good] ** 2)))
        idx = np.nonzero(ok)[0]
        outlier[idx[~good], j] = True
    slips = detect_cycle_slips(obs.transpose("time", "sv"), dual_frequency=opts.dual_frequency)
    if multi:  # the GPS wavelengths of the phase combinations: LLI only for the other systems
        lli = np.zeros_like(slips)
        for name in ("L1lli", "L1Clli"):
            if name in obs:
                lli |= (np.nan_to_num(obs[name].transpose("time", "sv").values).astype(int) & 1) == 1
        slips = np.where((letters == "G")[None, :], slips, lli)
    dt_tag, dt_sig = estimate_time_tag_offset(np.where(outlier, np.nan, resid), rdot)
    ds = xr.Dataset(coords={"time": obs["time"].values, "sv": svs})
    ds["residual"] = (("time", "sv"), resid, {"units": "m", "long_name": "pseudorange - range - common clock"})
    ds["fit"] = (("time", "sv"), fit, {"units": "m", "long_name": "bias + drift fit"})
    ds["residual_detrended"] = (("time", "sv"), resid - fit, {"units": "m"})
    ds["range_rate"] = (("time", "sv"), rdot, {"units": "m/s"})
    ds["elevation"] = (("time", "sv"), elev, {"units": "rad"})
    ds["outlier"] = (("time", "sv"), outlier.astype(np.int8), {"units": "1"})
    ds["cycle_slip"] = (("time", "sv"), slips.astype(np.int8), {"units": "1"})
    ds["clock"] = ("time", clock, {"units": "m", "long_name": "common receiver clock (median over satellites)"})
    ds["bias"] = ("sv", bias, {"units": "m", "long_name": "residual at the first epoch of the fit"})
    ds["drift"] = ("sv", drift, {"units": "m/s"})
    ds["fit_rms"] = ("sv", fit_rms, {"units": "m"})
    ds["n_obs"] = ("sv", n_obs, {"units": "1"})
    if multi:
        ds = ds.assign_coords(system=systems)
        ds["system_clock"] = (("time", "system"), sys_clock,
                              {"units": "m", "long_name": "common receiver clock of each system (median)"})
    ds["time"].attrs["time_system"] = "GPS"
    ds.attrs.update(systems="".join(systems), time_tag_offset=dt_tag, time_tag_offset_sigma=dt_sig, time_tag_offset_units="s",
                    dual_frequency=int(opts.dual_frequency), models_applied=int(apply_models), time_system="GPS")
    return ds

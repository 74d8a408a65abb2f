"""u-blox UBX binary logs through pyubx2: RXM-RAWX, RXM-SFRBX (GPS LNAV decoded), NAV-PVT.

* :func:`read_ubx` parses the stream once and returns a :class:`UbxLog` with

  - ``rawx``: ``xarray.Dataset`` over (``time``, ``sv``) with RINEX-3-style variables per
    signal, e.g. ``C1C`` (pseudorange, m), ``L1C`` (carrier phase, cycles), ``D1C`` (Doppler,
    Hz, positive when approaching), ``S1C`` (C/N0, dB-Hz), ``lock_1C`` (lock time, s),
    ``prstd_1C`` (pseudorange sigma, m), ``halfcyc_1C``; ``time`` is the receiver time tag
    (rcvTow + week, GPST scale); ``leap_seconds`` per epoch. Signal codes follow the u-blox
    gnssId/sigId table (u-blox F9/X20 interface descriptions, "GNSS signal identifiers") mapped
    to RINEX 3.04 observation codes; a pseudorange with prValid = 0 is NaN;
  - ``nav_pvt``: Dataset over ``time`` (GPST from iTOW and the GPS week): ``lat``/``lon``
    [rad], ``height`` (ellipsoidal, m), ``height_msl`` [m], ``vel_n``/``vel_e``/``vel_d`` [m/s],
    ``h_acc``/``v_acc`` [m], ``s_acc`` [m/s], ``num_sv``, ``fix_type``, ``carr_soln``, ``pdop``;
  - ``sfrbx``: ``pandas.DataFrame`` of the raw navigation words (``gnss``, ``sv``, ``sig_id``,
    ``freq_id`` (GLONASS: channel + 7), ``words``, ``record``);
  - ``ephemeris``: the GPS LNAV subframes 1-3 decoded into broadcast ephemerides
    (IS-GPS-200N §20.3.3.3-20.3.3.4, Tables 20-I, 20-III; parity §20.3.5.2), in the record
    record table of :mod:`navsofe.io.navrecords` (as :func:`navsofe.io.rinex.read_rinex_nav`), usable by
    :class:`navsofe.gnss.ephemeris.BroadcastEphemeris`.

A stream that ends inside a message, or a message whose checksum fails, raises
:class:`~navsofe.errors.DataFormatError` with the file name, the message number and the byte offset.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from navsofe.errors import DataFormatError
from navsofe.gpstime import (
    SECONDS_PER_WEEK,
    gps_seconds_to_datetime64,
    resolve_week_rollover,
    week_sow_to_gps_seconds,
)
from navsofe.io.navrecords import NAV_FIELDS, nav_records
from navsofe.io.text import open_binary

__all__ = ["UbxLog", "read_ubx", "decode_lnav_subframe", "lnav_parity_ok", "SIGNALS"]

_SYS = {0: "G", 1: "S", 2: "E", 3: "C", 5: "J", 6: "R", 7: "I"}
#: (gnssId, sigId) -> RINEX 3 band+attribute
SIGNALS = {
    (0, 0): "1C", (0, 3): "2L", (0, 4): "2S", (0, 6): "5I", (0, 7): "5Q",
    (1, 0): "1C",
    (2, 0): "1C", (2, 1): "1B", (2, 3): "5I", (2, 4): "5Q", (2, 5): "7I", (2, 6): "7Q", (2, 8): "6B",
    (2, 9): "6C", (2, 10): "6A",
    (3, 0): "2I", (3, 1): "2I", (3, 2): "7I", (3, 3): "7I", (3, 4): "6I", (3, 5): "1P", (3, 6): "1D",
    (3, 7): "5P", (3, 8): "5D",
    (5, 0): "1C", (5, 1): "1Z", (5, 4): "2S", (5, 5): "2L", (5, 8): "5I", (5, 9): "5Q",
    (6, 0): "1C", (6, 2): "2C",
    (7, 0): "5A",
}
_URA_M = [2.4, 3.4, 4.85, 6.85, 9.65, 13.65, 24.0, 48.0, 96.0, 192.0, 384.0, 768.0, 1536.0, 3072.0, 6144.0, np.nan]
_PI = 3.1415926535898  # IS-GPS-200 value of pi for semicircle conversion


@dataclass
class UbxLog:
    """Contents of a UBX log (see the module docstring)."""

    rawx: xr.Dataset
    nav_pvt: xr.Dataset
    sfrbx: pd.DataFrame
    ephemeris: xr.Dataset | None
    file: str
    #: broadcast ephemerides of every decoded system: {"G": LNAV, "E": I/NAV, "C": D1} record
    #: tables (:mod:`navsofe.io.ubx_gnss`); ``ephemeris`` is the GPS one
    navigation: dict | None = None


def _sv_name(gnss: int, sv: int) -> str:
    s = _SYS.get(gnss, "X")
    if s == "S" and sv >= 100:
        sv -= 100
    return f"{s}{sv:02d}"


# ----------------------------------------------------------------------------- LNAV decoding

_PARITY_MASKS = [  # data-bit indices (1..24) of each parity bit D25..D30, IS-GPS-200 Table 20-XIV
    [1, 2, 3, 5, 6, 10, 11, 12, 13, 14, 17, 18, 20, 23],
    [2, 3, 4, 6, 7, 11, 12, 13, 14, 15, 18, 19, 21, 24],
    [1, 3, 4, 5, 7, 8, 12, 13, 14, 15, 16, 19, 20, 22],
    [2, 4, 5, 6, 8, 9, 13, 14, 15, 16, 17, 20, 21, 23],
    [1, 3, 5, 6, 7, 9, 10, 14, 15, 16, 17, 18, 21, 22, 24],
    [3, 5, 6, 8, 9, 10, 11, 13, 15, 19, 22, 23, 24],
]
_PARITY_PREV = [29, 30, 29, 30, 30, 29]  # which of D29*, D30* enters D25..D30


def _bits(word: int) -> list[int]:
    """The 30 transmitted bits D1..D30 of a u-blox GPS word (bits 29..0)."""
    return [(word >> (29 - i)) & 1 for i in range(30)]


def lnav_parity_ok(d: list[int], d29s: int, d30s: int, data_inverted: bool) -> bool:
    """Check the (32,26) Hamming parity of one LNAV word (IS-GPS-200 §20.3.5.2).

    ``d`` the 30 bits as delivered; ``data_inverted`` True if bits 1-24 are still complemented by
    D30* as transmitted (then the source data are d_i = D_i xor D30*).
    """
    src = [b ^ d30s for b in d[:24]] if data_inverted else d[:24]
    for k, mask in enumerate(_PARITY_MASKS):
        p = d29s if _PARITY_PREV[k] == 29 else d30s
        for i in mask:
            p ^= src[i - 1]
        if p != d[24 + k]:
            return False
    return True


def _subframe_bits(words: list[int]) -> list[int] | None:
    """300 source data bits (parity positions as transmitted), or None on a parity failure.

    The receiver may deliver each 30-bit word either as transmitted (bits 1-24 complemented when
    D30* of the previous word is 1) or, as u-blox does, with the whole word XORed with D30*
    (data bits 1-24 are then the source bits). The reading of ``gnss_1730.ubx`` settles this: all
    800 GPS L1 C/A words pass the parity check in the second reading, 484 in the first. Both are
    tried here, u-blox's first; the transmitted word D is rebuilt and checked with
    :func:`lnav_parity_ok`, chaining the true D29*, D30* from word to word.
    """
    for whole_word_xored in (True, False):
        out: list[int] = []
        d29s = d30s = 0  # word 10 of the previous subframe ends in 00 by design (§20.3.5.2)
        ok = True
        for w in words:
            given = _bits(w)
            d = [b ^ d30s for b in given] if whole_word_xored else given  # as transmitted
            if not lnav_parity_ok(d, d29s, d30s, True):
                ok = False
                break
            out += [b ^ d30s for b in d[:24]] + d[24:]
            d29s, d30s = d[28], d[29]
        if ok:
            return out
    return None


def _u(bits: list[int], start: int, n: int) -> int:
    """Unsigned integer from subframe bits start..start+n-1 (1-based, IS-GPS-200 numbering)."""
    v = 0
    for b in bits[start - 1: start - 1 + n]:
        v = (v << 1) | b
    return v


def _s(bits: list[int], start: int, n: int) -> int:
    v = _u(bits, start, n)
    return v - (1 << n) if v >> (n - 1) else v


def _split_u(bits, a, na, b, nb) -> int:
    return (_u(bits, a, na) << nb) | _u(bits, b, nb)


def _split_s(bits, a, na, b, nb) -> int:
    v = _split_u(bits, a, na, b, nb)
    n = na + nb
    return v - (1 << n) if v >> (n - 1) else v


def decode_lnav_subframe(words: list[int]) -> dict | None:
    """Decode one GPS LNAV subframe (10 u-blox words) -> dict of SI values, or None.

    Subframe 1: week (10-bit), URA, health, IODC, T_GD, toc, af0-af2; subframe 2: IODE, Crs,
    Delta n, M0, Cuc, e, Cus, sqrt(A), toe, fit flag; subframe 3: Cic, Omega0, Cis, i0, Crc,
    omega, OmegaDot, IODE, IDOT (IS-GPS-200N Tables 20-I and 20-III, Figure 20-1). Angles are
    converted from semicircles to radians. Subframes 4/5 return only ``subframe`` and ``tow``.
    """
    if len(words) != 10:
        return None
    bits = _subframe_bits(words)
    if bits is None or _u(bits, 1, 8) != 0x8B:
        return None
    tow = _u(bits, 31, 17)  # TOW count of the *next* subframe start, 6-s units
    sfid = _u(bits, 50, 3)
    out: dict = {"subframe": sfid, "tow": tow * 6.0}
    if sfid == 1:
        out.update(
            week10=_u(bits, 61, 10), codes_l2=_u(bits, 71, 2), ura=_u(bits, 73, 4), health=_u(bits, 77, 6),
            iodc=_split_u(bits, 83, 2, 211, 8), l2p=_u(bits, 91, 1), tgd=_s(bits, 197, 8) * 2.0**-31,
            toc=_u(bits, 219, 16) * 16.0, af2=_s(bits, 241, 8) * 2.0**-55, af1=_s(bits, 249, 16) * 2.0**-43,
            af0=_s(bits, 271, 22) * 2.0**-31,
        )
    elif sfid == 2:
        out.update(
            iode=_u(bits, 61, 8), crs=_s(bits, 69, 16) * 2.0**-5, deltan=_s(bits, 91, 16) * 2.0**-43 * _PI,
            m0=_split_s(bits, 107, 8, 121, 24) * 2.0**-31 * _PI, cuc=_s(bits, 151, 16) * 2.0**-29,
            e=_split_u(bits, 167, 8, 181, 24) * 2.0**-33, cus=_s(bits, 211, 16) * 2.0**-29,
            sqrta=_split_u(bits, 227, 8, 241, 24) * 2.0**-19, toe=_u(bits, 271, 16) * 16.0,
            fit=_u(bits, 287, 1),
        )
    elif sfid == 3:
        out.update(
            cic=_s(bits, 61, 16) * 2.0**-29, omega0=_split_s(bits, 77, 8, 91, 24) * 2.0**-31 * _PI,
            cis=_s(bits, 121, 16) * 2.0**-29, i0=_split_s(bits, 137, 8, 151, 24) * 2.0**-31 * _PI,
            crc=_s(bits, 181, 16) * 2.0**-5, omega=_split_s(bits, 197, 8, 211, 24) * 2.0**-31 * _PI,
            omegadot=_s(bits, 241, 24) * 2.0**-43 * _PI, iode=_u(bits, 271, 8),
            idot=_s(bits, 279, 14) * 2.0**-43 * _PI,
        )
    elif sfid == 4 and _u(bits, 63, 6) == 56:  # page 18: ionosphere and UTC (Table 20-X, Figure 20-1 sheet 8)
        out.update(
            page=18,
            ion_alpha=[_s(bits, 69, 8) * 2.0**-30, _s(bits, 77, 8) * 2.0**-27,
                       _s(bits, 91, 8) * 2.0**-24, _s(bits, 99, 8) * 2.0**-24],
            ion_beta=[_s(bits, 107, 8) * 2.0**11, _s(bits, 121, 8) * 2.0**14,
                      _s(bits, 129, 8) * 2.0**16, _s(bits, 137, 8) * 2.0**16],
            a1=_s(bits, 151, 24) * 2.0**-50, a0=_split_s(bits, 181, 24, 211, 8) * 2.0**-30,
            tot=_u(bits, 219, 8) * 2.0**12, wnt=_u(bits, 227, 8), dt_ls=_s(bits, 241, 8),
            wn_lsf=_u(bits, 249, 8), dn=_u(bits, 257, 8), dt_lsf=_s(bits, 271, 8),
        )
    return out


def _ephemerides(sf: pd.DataFrame, week_ref: int | None) -> xr.Dataset | None:
    latest: dict[str, dict[int, dict]] = {}
    records: dict[tuple, list[float]] = {}
    meta: dict[tuple, tuple[str, np.datetime64]] = {}
    iono: dict | None = None
    gps = sf[(sf["gnss"] == 0) & (sf["sig_id"] == 0) & (sf["n_words"] == 10)]
    for sv, words in zip(gps["sv"], gps["words"], strict=True):
        d = decode_lnav_subframe(list(words))
        if d is not None and d.get("page") == 18:
            iono = d
        if d is None or d["subframe"] not in (1, 2, 3):
            continue
        cur = latest.setdefault(sv, {})
        cur[d["subframe"]] = d
        if len(cur) < 3 or not all(k in cur for k in (1, 2, 3)):
            continue
        s1, s2, s3 = cur[1], cur[2], cur[3]
        if not (s2["iode"] == s3["iode"] == (s1["iodc"] & 0xFF)):
            continue
        week = resolve_week_rollover(s1["week10"], reference=week_ref) if week_ref is not None else \
            resolve_week_rollover(s1["week10"])
        t_tx = s1["tow"] - 6.0
        # week of toe / toc relative to the transmission week (IS-GPS-200 §20.3.4.3)
        wk_toe = week + (1 if s2["toe"] - t_tx < -302400 else -1 if s2["toe"] - t_tx > 302400 else 0)
        wk_toc = week + (1 if s1["toc"] - t_tx < -302400 else -1 if s1["toc"] - t_tx > 302400 else 0)
        key = (sv, s2["iode"], s2["toe"])
        vals = {
            "SVclockBias": s1["af0"], "SVclockDrift": s1["af1"], "SVclockDriftRate": s1["af2"],
            "IODE": s2["iode"], "Crs": s2["crs"], "DeltaN": s2["deltan"], "M0": s2["m0"],
            "Cuc": s2["cuc"], "Eccentricity": s2["e"], "Cus": s2["cus"], "sqrtA": s2["sqrta"],
            "Toe": s2["toe"], "Cic": s3["cic"], "Omega0": s3["omega0"], "Cis": s3["cis"],
            "Io": s3["i0"], "Crc": s3["crc"], "omega": s3["omega"], "OmegaDot": s3["omegadot"],
            "IDOT": s3["idot"], "CodesL2": s1["codes_l2"], "GPSWeek": wk_toe, "L2Pflag": s1["l2p"],
            "SVacc": _URA_M[s1["ura"]], "health": s1["health"], "TGD": s1["tgd"], "IODC": s1["iodc"],
            "TransTime": t_tx, "FitIntvl": 4.0 if s2["fit"] == 0 else 6.0,
        }
        if key not in records:
            records[key] = [float(vals[f]) for f in NAV_FIELDS]
            meta[key] = (sv, gps_seconds_to_datetime64(week_sow_to_gps_seconds(wk_toc, s1["toc"])))
    if not records:
        return None
    keys = list(records)
    ds = nav_records([meta[k][0] for k in keys], [meta[k][1] for k in keys], [records[k] for k in keys])
    ds.attrs["reader"] = "navsofe UBX RXM-SFRBX GPS LNAV decoder"
    if iono is not None:
        ds.attrs["ion_alpha"] = np.array(iono["ion_alpha"])
        ds.attrs["ion_beta"] = np.array(iono["ion_beta"])
        ds.attrs["ion_alpha_units"] = ds.attrs["ion_beta_units"] = "s, s/semicircle, s/semicircle^2, s/semicircle^3"
        ds.attrs["leap_seconds"] = int(iono["dt_ls"])
        ds.attrs["utc_a0"] = iono["a0"]
        ds.attrs["utc_a1"] = iono["a1"]
    return ds


# ----------------------------------------------------------------------------- reading


def read_ubx(path: str | Path, *, decode_ephemeris: bool = True) -> UbxLog:
    """Read a u-blox UBX log (RXM-RAWX, RXM-SFRBX, NAV-PVT; other messages are skipped).

    Parameters
    ----------
    path : str or Path
        The binary log.
    decode_ephemeris : bool
        Decode the broadcast ephemerides of the RXM-SFRBX subframes (GPS LNAV, Galileo I/NAV,
        BeiDou D1).

    Returns
    -------
    UbxLog
        Raw measurements (time, sv) [m, Hz, dB-Hz], receiver solutions, subframes and the decoded
        ephemeris record tables.
    """
    from pyubx2 import UBXReader
    from pyubx2.exceptions import UBXMessageError, UBXParseError, UBXStreamError, UBXTypeError

    path = Path(path)
    stream = open_binary(path)
    rawx_rows: list[tuple] = []
    pvt_rows: list[dict] = []
    sf_rows: list[dict] = []
    count = 0
    with stream:
        reader = UBXReader(stream, protfilter=2, quitonerror=2, validate=1)
        pos = 0
        try:
            for _raw, msg in reader:
                count += 1
                ident = msg.identity
                if ident == "RXM-RAWX":
                    t = (msg.week, msg.rcvTow)
                    for i in range(1, msg.numMeas + 1):
                        g = getattr(msg, f"gnssId_{i:02d}")
                        rawx_rows.append((
                            t, msg.leapS, _sv_name(g, getattr(msg, f"svId_{i:02d}")),
                            SIGNALS.get((g, getattr(msg, f"sigId_{i:02d}")), f"X{g}{getattr(msg, f'sigId_{i:02d}')}"),
                            getattr(msg, f"prMes_{i:02d}") if getattr(msg, f"prValid_{i:02d}") else np.nan,
                            getattr(msg, f"cpMes_{i:02d}") if getattr(msg, f"cpValid_{i:02d}") else np.nan,
                            getattr(msg, f"doMes_{i:02d}"), getattr(msg, f"cno_{i:02d}"),
                            getattr(msg, f"locktime_{i:02d}") * 1e-3,
                            0.01 * 2.0 ** getattr(msg, f"prStd_{i:02d}"),
                            getattr(msg, f"halfCyc_{i:02d}"), msg.week,
                        ))
                elif ident == "NAV-PVT":
                    pvt_rows.append(dict(
                        itow=msg.iTOW, year=msg.year, month=msg.month, day=msg.day, lat=msg.lat, lon=msg.lon,
                        height=msg.height * 1e-3, height_msl=msg.hMSL * 1e-3, vel_n=msg.velN * 1e-3,
                        vel_e=msg.velE * 1e-3, vel_d=msg.velD * 1e-3, h_acc=msg.hAcc * 1e-3, v_acc=msg.vAcc * 1e-3,
                        s_acc=msg.sAcc * 1e-3, num_sv=msg.numSV, fix_type=msg.fixType, carr_soln=msg.carrSoln,
                        pdop=msg.pDOP, record=count,
                    ))
                elif ident == "RXM-SFRBX":
                    words = tuple(getattr(msg, f"dwrd_{i:02d}") for i in range(1, msg.numWords + 1))
                    sf_rows.append(dict(gnss=msg.gnssId, sv=_sv_name(msg.gnssId, msg.svId), sig_id=msg.sigId,
                                        freq_id=msg.freqId, n_words=msg.numWords, words=words, record=count,
                                        t_rawx=week_sow_to_gps_seconds(*rawx_rows[-1][0]) if rawx_rows else np.nan))
                pos = stream.tell()
        except (UBXStreamError, UBXParseError, UBXMessageError, UBXTypeError) as exc:
            where = "truncated: the file ends inside a" if isinstance(exc, UBXStreamError) else "corrupt"
            raise DataFormatError(f"{path.name}: record {count + 1} (UBX message number; it starts after byte "
                                  f"{pos}): {where} UBX message ({exc})") from None
    if count == 0:
        raise DataFormatError(f"{path.name}: record 1: no UBX messages found (not a UBX log?)")
    rawx = _rawx_dataset(rawx_rows)
    pvt = _pvt_dataset(pvt_rows, rawx)
    sf = pd.DataFrame(sf_rows, columns=["gnss", "sv", "sig_id", "freq_id", "n_words", "words", "record", "t_rawx"])
    week_ref = int(rawx_rows[0][-1]) if rawx_rows else None
    eph = _ephemerides(sf, week_ref) if decode_ephemeris and len(sf) else None
    if eph is not None:
        eph.attrs["file"] = str(path)
    nav = {"G": eph}
    if decode_ephemeris and len(sf):
        from navsofe.io.ubx_gnss import beidou_ephemerides, galileo_ephemerides, glonass_ephemerides

        nav["E"], nav["C"] = galileo_ephemerides(sf), beidou_ephemerides(sf)
        if (sf["gnss"] == 6).any() and rawx_rows:  # GPS - UTC as the receiver states it (RAWX leapS)
            nav["R"] = glonass_ephemerides(sf, int(rawx_rows[0][1]))
    nav = {k: v for k, v in nav.items() if v is not None}
    return UbxLog(rawx=rawx, nav_pvt=pvt, sfrbx=sf, ephemeris=eph, file=str(path), navigation=nav)


def _rawx_dataset(rows: list[tuple]) -> xr.Dataset:
    if not rows:
        return xr.Dataset(coords={"time": np.array([], dtype="datetime64[ns]"), "sv": np.array([], dtype="U3")})
    df = pd.DataFrame(rows, columns=["t", "leap", "sv", "sig", "pr", "cp", "do", "cno", "lock", "prstd", "half", "week"])
    # exact epochs: integer ns from week and the double rcvTow (a float of GPS seconds would be ~0.2 us coarse)
    wk = np.array([t[0] for t in df["t"]], dtype=np.int64)
    tow_ns = np.array([round(t[1] * 1e9) for t in df["t"]], dtype=np.int64)
    df["t"] = wk * 604800 * 1_000_000_000 + tow_ns
    times = np.unique(df["t"].values)
    svs = np.unique(df["sv"].values)
    ti = np.searchsorted(times, df["t"].values)
    si = np.searchsorted(svs, df["sv"].values)
    from navsofe.gpstime import GPS_EPOCH

    ds = xr.Dataset(coords={"time": GPS_EPOCH + times.astype("timedelta64[ns]"), "sv": svs})
    spec = [("C", "pr", "m", "pseudorange"), ("L", "cp", "cycles", "carrier phase"),
            ("D", "do", "Hz", "Doppler (positive approaching)"), ("S", "cno", "dB-Hz", "C/N0"),
            ("lock_", "lock", "s", "carrier lock time"), ("prstd_", "prstd", "m", "pseudorange sigma (receiver)"),
            ("halfcyc_", "half", "1", "half-cycle ambiguity resolved")]
    for sig in sorted(df["sig"].unique()):
        m = (df["sig"] == sig).values
        for prefix, col, unit, long in spec:
            arr = np.full((times.size, svs.size), np.nan)
            arr[ti[m], si[m]] = df[col].values[m]
            ds[f"{prefix}{sig}"] = (("time", "sv"), arr, {"units": unit, "long_name": f"{long}, signal {sig}"})
    leap = df.groupby("t")["leap"].first().reindex(times).values
    ds["leap_seconds"] = ("time", leap, {"units": "s", "long_name": "GPS-UTC leap seconds reported by the receiver"})
    ds["time"].attrs.update(time_system="GPS", long_name="receiver time tag (rcvTow, week)")
    ds.attrs.update(time_system="GPS", source="UBX-RXM-RAWX")
    return ds


def _pvt_dataset(rows: list[dict], rawx: xr.Dataset) -> xr.Dataset:
    if not rows:
        return xr.Dataset(coords={"time": np.array([], dtype="datetime64[ns]")})
    df = pd.DataFrame(rows)
    # GPS week from the UTC date (near the week boundary the UTC date and iTOW may straddle it)
    dates = pd.to_datetime(dict(year=df["year"], month=df["month"], day=df["day"])).values.astype("datetime64[ns]")
    from navsofe.gpstime import GPS_EPOCH

    days = (dates - GPS_EPOCH).astype("timedelta64[D]").astype(int)
    week = days // 7
    sow = df["itow"].values * 1e-3
    dow = days - 7 * week
    week = np.where((dow == 6) & (sow < 86400.0), week + 1, week)
    week = np.where((dow == 0) & (sow > SECONDS_PER_WEEK - 86400.0), week - 1, week)
    t = week_sow_to_gps_seconds(week, sow)
    ds = xr.Dataset(coords={"time": gps_seconds_to_datetime64(t)})
    units = {"lat": "rad", "lon": "rad", "height": "m", "height_msl": "m", "vel_n": "m/s", "vel_e": "m/s",
             "vel_d": "m/s", "h_acc": "m", "v_acc": "m", "s_acc": "m/s", "num_sv": "1", "fix_type": "1",
             "carr_soln": "1", "pdop": "1"}
    for k, u in units.items():
        v = df[k].values.astype(float)
        if k in ("lat", "lon"):
            v = np.deg2rad(v)
        ds[k] = ("time", v, {"units": u})
    ds["height"].attrs["long_name"] = "height above the WGS-84 ellipsoid"
    ds["height_msl"].attrs["long_name"] = "height above mean sea level (receiver geoid model)"
    ds["carr_soln"].attrs["long_name"] = "0 none, 1 RTK float, 2 RTK fixed"
    ds["time"].attrs.update(time_system="GPS", long_name="navigation epoch (iTOW)")
    ds.attrs.update(time_system="GPS", source="UBX-NAV-PVT")
    return ds

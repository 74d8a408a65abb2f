"""Galileo I/NAV, BeiDou D1/D2 and GLONASS navigation messages from u-blox RXM-SFRBX, decoded into ephemerides.

The tables are the record table of :mod:`navsofe.io.navrecords` (the GPS field layout, as RINEX 3
stores these systems): Galileo fields follow RINEX 3.04 Table A8 (``CodesL2`` = data sources,
``TGD`` = BGD(E5a/E1), ``IODC`` = BGD(E5b/E1), ``GPSWeek`` = the GST week + 1024, i.e. the
continuous GPS week), BeiDou Table A14 (``TGD`` = TGD1 (B1I), ``IODC`` = TGD2 (B2I), ``IODE`` =
AODE, ``GPSWeek`` = the BDT week + 1356 and the times of clock and ephemeris on **BDT**, which
:class:`navsofe.gnss.systems.BeidouEphemeris` converts).

* **Galileo E1-B I/NAV** (u-blox gnssId 2, sigId 1, 8 words): the even page part is words 0-3,
  the odd part words 4-7 (120 bits each, MSB first). The 128-bit data word is the even part's
  bits 2-113 and the odd part's bits 2-17; the CRC-24Q (generator 0x1864CFB) over the even part's
  bits 0-113 and the odd part's bits 0-81 is checked against the odd part's bits 82-105. Word
  types 1-5 (Galileo OS SIS ICD 2.0 §4.3.5, Tables 40-44; scale factors Table 60): ephemeris
  (IODnav, t_oe, M0, e, sqrt A / Omega0, i0, omega, IDOT / OmegaDot, Delta n, C_uc, C_us, C_rc,
  C_rs, SISA / C_ic, C_is, t_oc, a_f0, a_f1, a_f2) and word 5 (BGDs, health, WN, TOW); an
  ephemeris is emitted when words 1-4 with the same IODnav and a word 5 are in hand.
* **BeiDou D1** (MEO/IGSO; u-blox sigId 0 B1I or 4 B3I, 10 words of 30 bits): u-blox delivers
  each word with the information bits first (word 1: 26 bits, words 2-10: 22 bits) and the BCH
  parity after them; the BCH(15,11) code words (generator x^4 + x + 1) of words 2-10 are checked
  after splitting each word into its two 11-bit halves. Subframes 1-3 (BDS-SIS-ICD-B1I 3.0
  §5.2.4, Figures 5-4 to 5-6, Table 5-9): SOW, SatH1, AODC, URAI, WN, t_oc, TGD1, TGD2, the
  Klobuchar alpha/beta, a0-a2, AODE / Delta n, C_uc, M0, e, C_us, C_rc, C_rs, sqrt A, t_oe /
  i0, C_ic, OmegaDot, C_is, IDOT, Omega0, omega.
* **BeiDou D2** (GEO, PRN 1-5 and 59-63; u-blox sigId 1 B1I D2, 3 B2I D2, 10 B3I D2, or 0): the
  same words, BCH check and SOW; subframe 1 of each 3-s frame carries one of 10 pages (page number
  4 bits after the SOW), so an ephemeris takes one 30-s page cycle (§5.3.3, Figure 5-11): page 1
  SatH1, AODC, URAI, WN, t_oc, TGD1, TGD2; 3 a0, a1 (MSBs); 4 a1, a2, AODE, Delta n, C_uc; 5
  C_uc, M0, C_us, e; 6 e, sqrt A, C_ic; 7 C_ic, C_is, t_oe, i0; 8 i0, C_rc, C_rs, OmegaDot; 9
  OmegaDot, Omega0, omega; 10 omega, IDOT (the fields split over two pages are joined MSBs
  first, then sign-extended). Pages 1 and 3-10 are combined only when their SOWs are those of
  one cycle (SOW_1 + 3 (p - 1)) and t_oc = t_oe, so no page of another issue is mixed in; the
  record is the D1 one, and :class:`navsofe.gnss.systems.BeidouEphemeris` applies the GEO
  rotation.

* **GLONASS L1OF strings** (u-blox gnssId 6, 4 words: the 85-bit string MSB first, the idle
  bit first): strings 1-4 (GLONASS ICD 5.1 §4.4, Table 4.5; sign-magnitude fields) -> the
  PZ-90 state at t_b, tau_n, gamma_n, health, the channel from the u-blox freqId; the record
  table of :mod:`navsofe.io.rinex_nav3` (system "R"), integrated by
  :class:`navsofe.gnss.glonass.GlonassEphemeris`. The Hamming check bits are not verified (the
  shipped walk log has no GLONASS; the decoder is tested on synthetic strings).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import xarray as xr

from navsofe.gpstime import gps_seconds_to_datetime64, week_sow_to_gps_seconds
from navsofe.io.navrecords import NAV_FIELDS, nav_records

__all__ = ["inav_page", "decode_inav_word", "galileo_ephemerides", "decode_bds_d1_subframe", "beidou_ephemerides",
           "decode_bds_d2_page", "bds_d2_ephemeris",
           "crc24q_ok", "bch15_ok", "GST_WEEK_OFFSET", "BDT_WEEK_OFFSET", "glonass_string", "decode_glonass_string",
           "glonass_tb_gps", "glonass_ephemerides"]

_PI = 3.1415926535898
#: GPS week of GST week 0 (1999-08-22) and of BDT week 0 (2006-01-01)
GST_WEEK_OFFSET = 1024
BDT_WEEK_OFFSET = 1356


def _bits_of(words, nbits: int = 32) -> list[int]:
    out: list[int] = []
    for w in words:
        out += [(int(w) >> (nbits - 1 - i)) & 1 for i in range(nbits)]
    return out


def _u(b: list[int], start: int, n: int) -> int:
    v = 0
    for x in b[start:start + n]:
        v = (v << 1) | x
    return v


def _s(b: list[int], start: int, n: int) -> int:
    v = _u(b, start, n)
    return v - (1 << n) if v >> (n - 1) else v


def crc24q_ok(bits: list[int], crc: int) -> bool:
    """CRC-24Q (generator 0x1864CFB, zero initial register) of the bit sequence equals ``crc``."""
    reg = 0
    for b in bits:
        top = ((reg >> 23) & 1) ^ b
        reg = (reg << 1) & 0xFFFFFF
        if top:
            reg ^= 0x864CFB
    return reg == crc


# ----------------------------------------------------------------------------- Galileo I/NAV


def inav_page(words) -> list[int] | None:
    """The 128 data bits of an E1-B I/NAV nominal page (8 u-blox words), or None (CRC, parity of
    even/odd, alert page)."""
    if len(words) < 8:
        return None
    b = _bits_of(words[:8])
    even, odd = b[:120], b[128:248]
    if even[0] != 0 or odd[0] != 1 or even[1] or odd[1]:
        return None
    if not crc24q_ok(even[:114] + odd[:82], _u(odd, 82, 24)):
        return None
    return even[2:114] + odd[2:18]


def decode_inav_word(d: list[int]) -> dict | None:
    """Word types 0-5 of a 128-bit I/NAV data word -> dict of SI values (others: only ``type``)."""
    wt = _u(d, 0, 6)
    out: dict = {"type": wt}
    if wt == 0 and _u(d, 6, 2) == 2:
        out.update(wn=_u(d, 96, 12), tow=_u(d, 108, 20))
    elif wt == 1:
        out.update(iod=_u(d, 6, 10), toe=_u(d, 16, 14) * 60.0, m0=_s(d, 30, 32) * 2.0**-31 * _PI,
                   e=_u(d, 62, 32) * 2.0**-33, sqrta=_u(d, 94, 32) * 2.0**-19)
    elif wt == 2:
        out.update(iod=_u(d, 6, 10), omega0=_s(d, 16, 32) * 2.0**-31 * _PI, i0=_s(d, 48, 32) * 2.0**-31 * _PI,
                   omega=_s(d, 80, 32) * 2.0**-31 * _PI, idot=_s(d, 112, 14) * 2.0**-43 * _PI)
    elif wt == 3:
        out.update(iod=_u(d, 6, 10), omegadot=_s(d, 16, 24) * 2.0**-43 * _PI, deltan=_s(d, 40, 16) * 2.0**-43 * _PI,
                   cuc=_s(d, 56, 16) * 2.0**-29, cus=_s(d, 72, 16) * 2.0**-29, crc=_s(d, 88, 16) * 2.0**-5,
                   crs=_s(d, 104, 16) * 2.0**-5, sisa=_u(d, 120, 8))
    elif wt == 4:
        out.update(iod=_u(d, 6, 10), svid=_u(d, 16, 6), cic=_s(d, 22, 16) * 2.0**-29, cis=_s(d, 38, 16) * 2.0**-29,
                   toc=_u(d, 54, 14) * 60.0, af0=_s(d, 68, 31) * 2.0**-34, af1=_s(d, 99, 21) * 2.0**-46,
                   af2=_s(d, 120, 6) * 2.0**-59)
    elif wt == 5:
        out.update(bgd_e5a=_s(d, 47, 10) * 2.0**-32, bgd_e5b=_s(d, 57, 10) * 2.0**-32, e5b_hs=_u(d, 67, 2),
                   e1b_hs=_u(d, 69, 2), e5b_dvs=_u(d, 71, 1), e1b_dvs=_u(d, 72, 1), wn=_u(d, 73, 12),
                   tow=_u(d, 85, 20))
    return out


def _sisa_m(n: int) -> float:
    """SISA index -> metres (Galileo OS SIS ICD Table 89)."""
    if n < 50:
        return n * 0.01
    if n < 75:
        return 0.5 + (n - 50) * 0.02
    if n < 100:
        return 1.0 + (n - 75) * 0.04
    if n < 126:
        return 2.0 + (n - 100) * 0.16
    return np.nan


def galileo_ephemerides(sf: pd.DataFrame) -> xr.Dataset | None:
    """Galileo ephemerides from the E1-B I/NAV pages of an SFRBX table (``read_ubx(...).sfrbx``)."""
    rows = sf[(sf["gnss"] == 2) & (sf["sig_id"] == 1) & (sf["n_words"] >= 8)]
    words_by_sv: dict[str, dict[int, dict]] = {}
    records: dict[tuple, list[float]] = {}
    meta: dict[tuple, tuple] = {}
    for sv, words in zip(rows["sv"], rows["words"], strict=True):
        d = inav_page(list(words))
        if d is None:
            continue
        w = decode_inav_word(d)
        if w["type"] not in (1, 2, 3, 4, 5):
            continue
        cur = words_by_sv.setdefault(sv, {})
        cur[w["type"]] = w
        if not all(k in cur for k in (1, 2, 3, 4, 5)):
            continue
        w1, w2, w3, w4, w5 = (cur[k] for k in (1, 2, 3, 4, 5))
        if not (w1["iod"] == w2["iod"] == w3["iod"] == w4["iod"]):
            continue
        week = w5["wn"] + GST_WEEK_OFFSET
        tow = w5["tow"]
        wk_toe = week + (1 if w1["toe"] - tow < -302400 else -1 if w1["toe"] - tow > 302400 else 0)
        wk_toc = week + (1 if w4["toc"] - tow < -302400 else -1 if w4["toc"] - tow > 302400 else 0)
        key = (sv, w1["iod"], w1["toe"])
        if key in records:
            continue
        health = (w5["e1b_hs"] << 1) | w5["e1b_dvs"]
        vals = {"SVclockBias": w4["af0"], "SVclockDrift": w4["af1"], "SVclockDriftRate": w4["af2"],
                "IODE": w1["iod"], "Crs": w3["crs"], "DeltaN": w3["deltan"], "M0": w1["m0"], "Cuc": w3["cuc"],
                "Eccentricity": w1["e"], "Cus": w3["cus"], "sqrtA": w1["sqrta"], "Toe": w1["toe"],
                "Cic": w4["cic"], "Omega0": w2["omega0"], "Cis": w4["cis"], "Io": w2["i0"], "Crc": w3["crc"],
                "omega": w2["omega"], "OmegaDot": w3["omegadot"], "IDOT": w2["idot"], "CodesL2": 517.0,
                "GPSWeek": wk_toe, "L2Pflag": 0.0, "SVacc": _sisa_m(w3["sisa"]), "health": float(health),
                "TGD": w5["bgd_e5a"], "IODC": w5["bgd_e5b"], "TransTime": float(tow), "FitIntvl": 4.0}
        records[key] = [float(vals[f]) for f in NAV_FIELDS]
        meta[key] = (sv, gps_seconds_to_datetime64(week_sow_to_gps_seconds(wk_toc, w4["toc"])))
    if not records:
        return None
    keys = list(records)
    ds = nav_records([meta[k][0] for k in keys], [meta[k][1] for k in keys], [records[k] for k in keys])
    ds.attrs.update(reader="navsofe UBX RXM-SFRBX Galileo E1-B I/NAV decoder", system="E", time_system="GST",
                    tgd_meaning="TGD = BGD(E5a/E1), IODC = BGD(E5b/E1) [s]")
    return ds


# ----------------------------------------------------------------------------- BeiDou D1


def bch15_ok(code: int) -> bool:
    """A BCH(15,11) code word (11 information bits then 4 parity bits) has a zero syndrome
    for the generator g(x) = x^4 + x + 1 (BDS-SIS-ICD-B1I §5.1.3)."""
    reg = code
    for i in range(14, 3, -1):
        if (reg >> i) & 1:
            reg ^= 0b10011 << (i - 4)
    return reg == 0


def _d1_bits(words) -> list[int] | None:
    """The 26 + 9 x 22 = 224 information bits of a D1 subframe, or None on a BCH failure."""
    out: list[int] = []
    for k, w in enumerate(words[:10]):
        w = int(w) & 0x3FFFFFFF
        if k == 0:
            out += [(w >> (29 - i)) & 1 for i in range(26)]
            continue
        info = w >> 8
        par = w & 0xFF
        hi, lo = info >> 11, info & 0x7FF
        if not (bch15_ok((hi << 4) | (par >> 4)) and bch15_ok((lo << 4) | (par & 0xF))):
            return None
        out += [(info >> (21 - i)) & 1 for i in range(22)]
    return out


def _field(b: list[int], parts: list[tuple[int, int]], signed: bool = False) -> int:
    """A field spread over (word, n_bits) parts in order: word 1 starts at info bit 0 (26 bits),
    word k >= 2 at 26 + 22 (k - 2); each part continues where the word's previous field ended."""
    v = 0
    n = 0
    for start, nb in parts:
        v = (v << nb) | _u(b, start, nb)
        n += nb
    return v - (1 << n) if signed and v >> (n - 1) else v


def _w(k: int, off: int = 0) -> int:
    """Index of information bit ``off`` of D1 word k (1-based)."""
    return off if k == 1 else 26 + 22 * (k - 2) + off


def decode_bds_d1_subframe(words) -> dict | None:
    """Decode one D1 subframe (10 u-blox words) -> dict of SI values (subframes 1-3), or None."""
    if len(words) < 10:
        return None
    b = _d1_bits(words)
    if b is None or _u(b, 0, 11) != 0x712:
        return None
    fra = _u(b, 15, 3)
    sow = _field(b, [(_w(1, 18), 8), (_w(2, 0), 12)])
    out: dict = {"subframe": fra, "sow": sow}
    if fra == 1:
        out.update(
            sath1=_u(b, _w(2, 12), 1), aodc=_u(b, _w(2, 13), 5), urai=_u(b, _w(2, 18), 4), wn=_u(b, _w(3, 0), 13),
            toc=_field(b, [(_w(3, 13), 9), (_w(4, 0), 8)]) * 8.0, tgd1=_s(b, _w(4, 8), 10) * 1e-10,
            tgd2=_field(b, [(_w(4, 18), 4), (_w(5, 0), 6)], True) * 1e-10,
            a2=_field(b, [(_w(8, 4), 11)], True) * 2.0**-66,
            a0=_field(b, [(_w(8, 15), 7), (_w(9, 0), 17)], True) * 2.0**-33,
            a1=_field(b, [(_w(9, 17), 5), (_w(10, 0), 17)], True) * 2.0**-50, aode=_u(b, _w(10, 17), 5),
        )
    elif fra == 2:
        out.update(
            deltan=_field(b, [(_w(2, 12), 10), (_w(3, 0), 6)], True) * 2.0**-43 * _PI,
            cuc=_field(b, [(_w(3, 6), 16), (_w(4, 0), 2)], True) * 2.0**-31,
            m0=_field(b, [(_w(4, 2), 20), (_w(5, 0), 12)], True) * 2.0**-31 * _PI,
            e=_field(b, [(_w(5, 12), 10), (_w(6, 0), 22)]) * 2.0**-33,
            cus=_field(b, [(_w(7, 0), 18)], True) * 2.0**-31,
            crc=_field(b, [(_w(7, 18), 4), (_w(8, 0), 14)], True) * 2.0**-6,
            crs=_field(b, [(_w(8, 14), 8), (_w(9, 0), 10)], True) * 2.0**-6,
            sqrta=_field(b, [(_w(9, 10), 12), (_w(10, 0), 20)]) * 2.0**-19,
            toe_msb=_u(b, _w(10, 20), 2),
        )
    elif fra == 3:
        out.update(
            toe_lsb=_field(b, [(_w(2, 12), 10), (_w(3, 0), 5)]),
            i0=_field(b, [(_w(3, 5), 17), (_w(4, 0), 15)], True) * 2.0**-31 * _PI,
            cic=_field(b, [(_w(4, 15), 7), (_w(5, 0), 11)], True) * 2.0**-31,
            omegadot=_field(b, [(_w(5, 11), 11), (_w(6, 0), 13)], True) * 2.0**-43 * _PI,
            cis=_field(b, [(_w(6, 13), 9), (_w(7, 0), 9)], True) * 2.0**-31,
            idot=_field(b, [(_w(7, 9), 13), (_w(8, 0), 1)], True) * 2.0**-43 * _PI,
            omega0=_field(b, [(_w(8, 1), 21), (_w(9, 0), 11)], True) * 2.0**-31 * _PI,
            omega=_field(b, [(_w(9, 11), 11), (_w(10, 0), 21)], True) * 2.0**-31 * _PI,
        )
    return out


#: D2 subframe 1 pages 1 and 3-10 (BDS-SIS-ICD-B1I 3.0 §5.3.3, Figure 5-11): the fields of each
#: page in transmission order after the page number, as (name, [(word, first info bit, n bits),
#: ...]); the info bits of word 1 are 0-25, of words 2-10 0-21 (the parity bits not counted);
#: "_msb"/"_lsb": the two pieces of a field that continues on the next page
_D2_PAGES: dict[int, list[tuple[str, list[tuple[int, int, int]]]]] = {
    1: [("sath1", [(2, 16, 1)]), ("aodc", [(2, 17, 5)]), ("urai", [(3, 0, 4)]), ("wn", [(3, 4, 13)]),
        ("toc", [(3, 17, 5), (4, 0, 12)]), ("tgd1", [(4, 12, 10)]), ("tgd2", [(5, 0, 10)])],
    3: [("a0", [(4, 10, 12), (5, 0, 12)]), ("a1_msb", [(5, 12, 4)])],
    4: [("a1_lsb", [(2, 16, 6), (3, 0, 12)]), ("a2", [(3, 12, 10), (4, 0, 1)]), ("aode", [(4, 1, 5)]),
        ("deltan", [(4, 6, 16)]), ("cuc_msb", [(5, 0, 14)])],
    5: [("cuc_lsb", [(2, 16, 4)]), ("m0", [(2, 20, 2), (3, 0, 22), (4, 0, 8)]), ("cus", [(4, 8, 14), (5, 0, 4)]),
        ("e_msb", [(5, 4, 10)])],
    6: [("e_lsb", [(2, 16, 6), (3, 0, 16)]), ("sqrta", [(3, 16, 6), (4, 0, 22), (5, 0, 4)]), ("cic_msb", [(5, 4, 10)])],
    7: [("cic_lsb", [(2, 16, 6), (3, 0, 2)]), ("cis", [(3, 2, 18)]), ("toe", [(3, 20, 2), (4, 0, 15)]),
        ("i0_msb", [(4, 15, 7), (5, 0, 14)])],
    8: [("i0_lsb", [(2, 16, 6), (3, 0, 5)]), ("crc", [(3, 5, 17), (4, 0, 1)]), ("crs", [(4, 1, 18)]),
        ("omegadot_msb", [(4, 19, 3), (5, 0, 16)])],
    9: [("omegadot_lsb", [(2, 16, 5)]), ("omega0", [(2, 21, 1), (3, 0, 22), (4, 0, 9)]),
        ("omega_msb", [(4, 9, 13), (5, 0, 14)])],
    10: [("omega_lsb", [(2, 16, 5)]), ("idot", [(2, 21, 1), (3, 0, 13)])],
}
#: signed (two's complement) D2 fields, whole or reassembled, and the scale factors of all
#: (BDS-SIS-ICD-B1I 3.0 Table 5-9, the same as D1; TGDs 0.1 ns; toc, toe 2^3 s)
_D2_SIGNED = {"tgd1", "tgd2", "a0", "a1", "a2", "deltan", "cuc", "m0", "cus", "cic", "cis", "i0", "crc", "crs",
              "omegadot", "omega0", "omega", "idot"}
_D2_SCALE = {"toc": 8.0, "tgd1": 1e-10, "tgd2": 1e-10, "a0": 2.0**-33, "a1": 2.0**-50, "a2": 2.0**-66,
             "deltan": 2.0**-43 * _PI, "cuc": 2.0**-31, "m0": 2.0**-31 * _PI, "e": 2.0**-33, "cus": 2.0**-31,
             "sqrta": 2.0**-19, "cic": 2.0**-31, "cis": 2.0**-31, "toe": 8.0, "i0": 2.0**-31 * _PI,
             "crc": 2.0**-6, "crs": 2.0**-6, "omegadot": 2.0**-43 * _PI, "omega0": 2.0**-31 * _PI,
             "omega": 2.0**-31 * _PI, "idot": 2.0**-43 * _PI}
#: the fields split over two pages: (name, MSB piece, LSB piece, LSB bits)
_D2_SPLIT = [("a1", "a1_msb", "a1_lsb", 18), ("cuc", "cuc_msb", "cuc_lsb", 4), ("e", "e_msb", "e_lsb", 22),
             ("cic", "cic_msb", "cic_lsb", 8), ("i0", "i0_msb", "i0_lsb", 11),
             ("omegadot", "omegadot_msb", "omegadot_lsb", 5), ("omega", "omega_msb", "omega_lsb", 5)]
#: the width [bits] of each page field or piece
_D2_WIDTH = {name: sum(n for _, _, n in parts) for fields in _D2_PAGES.values() for name, parts in fields}


def _bits_n(n: int, v: int) -> int:
    return v - (1 << n) if v >> (n - 1) else v


def decode_bds_d2_page(words) -> dict | None:
    """Decode one D2 subframe (GEO, 10 u-blox words, BCH-checked like D1) -> ``subframe``,
    ``sow`` and, for subframe 1, ``page`` and the raw integers of the page's fields
    (:data:`_D2_PAGES`; pieces of split fields unsigned), or None. Page 2 (ionosphere) and
    subframes 2-5 give only the header."""
    if len(words) < 10:
        return None
    b = _d1_bits(words)
    if b is None or _u(b, 0, 11) != 0x712:
        return None
    out: dict = {"subframe": _u(b, 15, 3), "sow": _field(b, [(_w(1, 18), 8), (_w(2, 0), 12)])}
    if out["subframe"] != 1:
        return out
    out["page"] = page = _u(b, _w(2, 12), 4)
    for name, parts in _D2_PAGES.get(page, []):
        out[name] = _field(b, [(_w(k, off), n) for k, off, n in parts])
        if name in _D2_SIGNED:
            out[name] = _bits_n(_D2_WIDTH[name], out[name])
    return out


def bds_d2_ephemeris(pages: dict[int, dict]) -> dict | None:
    """One D2 ephemeris (SI values, the names of :func:`decode_bds_d1_subframe`) from subframe-1
    pages 1 and 3-10 of one 30-s page cycle, or None: page p must carry SOW = SOW_1 + 3 (p - 1)
    (one page per 3-s frame, so no page of another cycle, AODE or t_oe is mixed in), and t_oc
    (page 1) must equal t_oe (page 7), as the ICD issues them together."""
    need = (1, 3, 4, 5, 6, 7, 8, 9, 10)
    if not all(p in pages for p in need):
        return None
    sow1 = pages[1]["sow"]
    if any(pages[p]["sow"] != sow1 + 3 * (p - 1) for p in need):
        return None
    raw: dict = {}
    for p in need:
        raw.update({k: v for k, v in pages[p].items() if k not in ("subframe", "sow", "page")})
    for name, msb, lsb, n_lsb in _D2_SPLIT:
        v = (raw.pop(msb) << n_lsb) | raw.pop(lsb)
        raw[name] = _bits_n(_D2_WIDTH[msb] + n_lsb, v) if name in _D2_SIGNED else v
    if raw["toc"] != raw["toe"]:
        return None
    out = {k: raw[k] * _D2_SCALE[k] if k in _D2_SCALE else raw[k] for k in raw}
    out["sow"] = sow1
    return out


def _bds_record(s1: dict, s2: dict, s3: dict, toe: float) -> tuple[list[float], float, np.datetime64]:
    """The record-table row of a BeiDou ephemeris (fields of :func:`decode_bds_d1_subframe`:
    ``s1`` clock and header, ``s2``/``s3`` orbit), its week, and t_oc as a datetime64 (BDT)."""
    week = s1["wn"] + BDT_WEEK_OFFSET
    vals = {"SVclockBias": s1["a0"], "SVclockDrift": s1["a1"], "SVclockDriftRate": s1["a2"],
            "IODE": s1["aode"], "Crs": s2["crs"], "DeltaN": s2["deltan"], "M0": s2["m0"], "Cuc": s2["cuc"],
            "Eccentricity": s2["e"], "Cus": s2["cus"], "sqrtA": s2["sqrta"], "Toe": toe, "Cic": s3["cic"],
            "Omega0": s3["omega0"], "Cis": s3["cis"], "Io": s3["i0"], "Crc": s2["crc"], "omega": s3["omega"],
            "OmegaDot": s3["omegadot"], "IDOT": s3["idot"], "CodesL2": 0.0, "GPSWeek": float(week),
            "L2Pflag": 0.0, "SVacc": float(s1["urai"]), "health": float(s1["sath1"]), "TGD": s1["tgd1"],
            "IODC": s1["tgd2"], "TransTime": float(s1["sow"]), "FitIntvl": np.nan}
    wk_toc = week + (1 if s1["toc"] - s1["sow"] < -302400 else -1 if s1["toc"] - s1["sow"] > 302400 else 0)
    return ([float(vals[f]) for f in NAV_FIELDS], float(week),
            gps_seconds_to_datetime64(week_sow_to_gps_seconds(wk_toc, s1["toc"])))


#: u-blox sigIds read for BeiDou: 0 B1I D1, 4 B3I D1 (MEO/IGSO); 1 B1I D2, 3 B2I D2, 10 B3I D2
#: and 0 (receivers without a sigId write 0) for GEO
_BDS_D1_SIGS = (0, 4)
_BDS_D2_SIGS = (0, 1, 3, 10)


def beidou_ephemerides(sf: pd.DataFrame) -> xr.Dataset | None:
    """BeiDou ephemerides from an SFRBX table (times on BDT): D1 subframes 1-3 of MEO/IGSO
    satellites, D2 subframe-1 pages 1-10 of GEO satellites (PRN 1-5, 59-63)."""
    rows = sf[(sf["gnss"] == 3) & (sf["sig_id"].isin(_BDS_D1_SIGS + _BDS_D2_SIGS)) & (sf["n_words"] >= 10)]
    latest: dict[str, dict[int, dict]] = {}
    d2: dict[tuple, dict[int, dict]] = {}
    records: dict[tuple, list[float]] = {}
    meta: dict[tuple, tuple] = {}
    for sv, sig, words in zip(rows["sv"], rows["sig_id"], rows["words"], strict=True):
        prn = int(sv[1:])
        if prn <= 5 or prn >= 59:  # GEO: D2
            if int(sig) not in _BDS_D2_SIGS:
                continue
            p = decode_bds_d2_page(list(words))
            if p is None or p["subframe"] != 1:
                continue
            cur = d2.setdefault((sv, int(sig)), {})
            cur[p["page"]] = p
            if p["page"] != 10:
                continue
            eph = bds_d2_ephemeris(cur)
            if eph is None:
                continue
            key = (sv, eph["aode"], eph["toe"])
            if key not in records:
                records[key], _, toc = _bds_record(eph, eph, eph, eph["toe"])
                meta[key] = (sv, toc)
            continue
        if int(sig) not in _BDS_D1_SIGS:
            continue
        d = decode_bds_d1_subframe(list(words))
        if d is None or d["subframe"] not in (1, 2, 3):
            continue
        cur = latest.setdefault(sv, {})
        cur[d["subframe"]] = d
        if not all(k in cur for k in (1, 2, 3)):
            continue
        s1, s2, s3 = cur[1], cur[2], cur[3]
        # the three subframes of one frame: consecutive SOW (6 s apart)
        if not (s2["sow"] - s1["sow"] == 6 and s3["sow"] - s2["sow"] == 6):
            continue
        toe = ((s2["toe_msb"] << 15) | s3["toe_lsb"]) * 8.0
        key = (sv, s1["aode"], toe)
        if key in records:
            continue
        records[key], _, toc = _bds_record(s1, s2, s3, toe)
        meta[key] = (sv, toc)
    if not records:
        return None
    keys = list(records)
    ds = nav_records([meta[k][0] for k in keys], [meta[k][1] for k in keys], [records[k] for k in keys])
    ds.attrs.update(reader="navsofe UBX RXM-SFRBX BeiDou D1/D2 decoder", system="C", time_system="BDT",
                    tgd_meaning="TGD = TGD1 (B1I), IODC = TGD2 (B2I) [s]; toc/toe on BDT")
    return ds


# ----------------------------------------------------------------------------- GLONASS L1OF strings


def _sm(b: list[int], start: int, n: int) -> int:
    """A GLONASS sign-magnitude field: the first bit is the sign (1 negative), the rest the magnitude."""
    mag = _u(b, start + 1, n - 1)
    return -mag if b[start] else mag


def glonass_string(words) -> list[int] | None:
    """The 85 bits of a GLONASS navigation string (ICD bits 85 .. 1, MSB first, the idle bit
    first) from the 4 u-blox words, or None when the idle bit is not 0. The Hamming code (the
    last 8 bits) is not checked."""
    if len(words) < 3:
        return None
    b = _bits_of(list(words)[:4] + [0] * (4 - min(len(words), 4)))[:85]
    return None if b[0] else b


def decode_glonass_string(b: list[int]) -> dict:
    """Strings 1-4 of an 85-bit GLONASS string (GLONASS ICD 5.1 §4.4, Table 4.5) -> SI values.

    Index 0 is ICD bit 85 (idle); m (bits 84-81) is the string number. String 1: P1, t_k (h,
    min, 30 s), x', x'', x; 2: B_n, P2, t_b (15-min units), y', y'', y; 3: P3, gamma_n, P,
    l_n, z', z'', z; 4: tau_n, delta tau_n, E_n, P4, F_T, N_T, n, M. Positions 2^-11 km,
    velocities 2^-20 km/s, accelerations 2^-30 km/s^2, gamma 2^-40, tau 2^-30 s; signed
    fields are sign-magnitude.
    """
    m = _u(b, 1, 4)
    out: dict = {"string": m}
    if m in (1, 2, 3):
        axis = "xyz"[m - 1]
        out.update({f"v{axis}": _sm(b, 21, 24) * 2.0**-20 * 1e3, f"a{axis}": _sm(b, 45, 5) * 2.0**-30 * 1e3,
                    axis: _sm(b, 50, 27) * 2.0**-11 * 1e3})
    if m == 1:
        out.update(p1=_u(b, 7, 2), tk=_u(b, 9, 5) * 3600.0 + _u(b, 14, 6) * 60.0 + _u(b, 20, 1) * 30.0)
    elif m == 2:
        out.update(bn=_u(b, 5, 3), p2=_u(b, 8, 1), tb=_u(b, 9, 7) * 900.0)
    elif m == 3:
        out.update(p3=_u(b, 5, 1), gamma_n=_sm(b, 6, 11) * 2.0**-40, p=_u(b, 18, 2), ln=_u(b, 20, 1))
    elif m == 4:
        out.update(tau_n=_sm(b, 5, 22) * 2.0**-30, dtau_n=_sm(b, 27, 5) * 2.0**-30, en=_u(b, 32, 5),
                   p4=_u(b, 51, 1), ft=_u(b, 52, 4), nt=_u(b, 59, 11), n=_u(b, 70, 5), m_type=_u(b, 75, 2))
    return out


def glonass_tb_gps(tb: float, t_near_gps: float, leap_seconds: int) -> float:
    """GPS time [s] of t_b (seconds of the Moscow day, UTC(SU) + 3 h) for the day nearest to the
    reception time ``t_near_gps`` [GPS s]; ``leap_seconds`` = GPS - UTC [s]."""
    moscow = t_near_gps - leap_seconds + 10800.0  # seconds since the GPS epoch on the UTC(SU)+3 h scale
    day0 = np.floor(moscow / 86400.0) * 86400.0
    cand = day0 + tb + np.array([-86400.0, 0.0, 86400.0])
    t = cand[np.argmin(np.abs(cand - moscow))]
    return float(t - 10800.0 + leap_seconds)


def glonass_ephemerides(sf: pd.DataFrame, leap_seconds: int) -> xr.Dataset | None:
    """GLONASS ephemerides (the record table of :mod:`navsofe.io.rinex_nav3`, system "R") from the
    L1OF strings of an SFRBX table (u-blox gnssId 6): strings 1-4 of one frame (t_b of string 2,
    received within 10 s) give the PZ-90 state at t_b (GPST from the reception time and
    ``leap_seconds``), tau_n (stored as -tau_n, the RINEX sign), gamma_n, health (B_n's MSB or
    l_n) and the frequency channel (u-blox freqId - 7, when the table has ``freq_id``)."""
    rows = sf[(sf["gnss"] == 6) & (sf["n_words"] >= 4)]
    have_freq = "freq_id" in sf.columns
    cur: dict[str, dict[int, tuple[dict, float]]] = {}
    out: dict[tuple, dict] = {}
    for _, r in rows.iterrows():
        b = glonass_string(r["words"])
        if b is None:
            continue
        d = decode_glonass_string(b)
        if d["string"] not in (1, 2, 3, 4):
            continue
        t_rx = float(r["t_rawx"])
        c = cur.setdefault(r["sv"], {})
        c[d["string"]] = (d, t_rx)
        if d["string"] != 4 or not all(k in c for k in (1, 2, 3)):
            continue
        ts = [c[k][1] for k in (1, 2, 3, 4)]
        if not (np.all(np.isfinite(ts)) and max(ts) - min(ts) <= 10.0 and np.all(np.diff(ts) >= 0)):
            continue
        s1, s2, s3, s4 = (c[k][0] for k in (1, 2, 3, 4))
        t_b = glonass_tb_gps(s2["tb"], ts[1], leap_seconds)
        key = (r["sv"], t_b)
        if key in out:
            continue
        chan = float(r["freq_id"]) - 7.0 if have_freq and np.isfinite(r["freq_id"]) else np.nan
        out[key] = dict(sv=r["sv"], t_toe=t_b, tau_n=-s4["tau_n"], gamma_n=s3["gamma_n"], frame_time=s1["tk"],
                        x=s1["x"], vx=s1["vx"], ax=s1["ax"], health=float((s2["bn"] >> 2) | s3["ln"]), y=s2["y"],
                        vy=s2["vy"], ay=s2["ay"], channel=chan, z=s3["z"], vz=s3["vz"], az=s3["az"],
                        age=float(s4["en"]))
    if not out:
        return None
    recs = sorted(out.values(), key=lambda v: (v["sv"], v["t_toe"]))
    ds = xr.Dataset(coords={"record": np.arange(len(recs))})
    ds["sv"] = ("record", np.array([v["sv"] for v in recs], dtype="U3"))
    t = np.array([v["t_toe"] for v in recs])
    ds["toc"] = ("record", gps_seconds_to_datetime64(t), {"long_name": "t_b, GPST"})
    ds["t_toe"] = ("record", t, {"units": "s since 1980-01-06 GPST"})
    units = {"tau_n": "s", "gamma_n": "1", "frame_time": "s", "health": "1", "channel": "1", "age": "day"}
    for name in ("tau_n", "gamma_n", "frame_time", "x", "vx", "ax", "health", "y", "vy", "ay", "channel", "z", "vz",
                 "az", "age"):
        unit = units.get(name, "m" if len(name) == 1 else "m/s" if name[0] == "v" else "m/s^2")
        ds[name] = ("record", np.array([v[name] for v in recs], dtype=float), {"units": unit})
    ds.attrs.update(reader="navsofe UBX RXM-SFRBX GLONASS L1OF string decoder (strings 1-4)", system="R",
                    time_system="GPS", leap_seconds=int(leap_seconds),
                    tau_meaning="tau_n = -tau_n of the ICD (the RINEX sign): clock = tau_n + gamma_n (t - t_b)")
    return ds

"""Export of a navsofe solution Dataset (``navsofe_kind = "solution"``): RTKLIB ``.pos`` text and KML.

``.pos``: RTKLIB's solution format (RTKLIB manual App. B.5) with GPST date/time, latitude and
longitude [deg], ellipsoidal height [m], Q (1 where GNSS aided the epoch, 5 where it did
not, e.g. in outages: RTKLIB has no code for inertial coasting), ns = 0, and the sigmas sdn,
sde, sdu [m] and velocities vn, ve, vu [m/s]. The position is the solution's own (the IMU's),
or ``position`` = (lat, lon, alt) arrays given by the caller at the solution's epochs, named
by ``point`` in the header (the antenna: :func:`navsofe.ins.solution.antenna_track`).

KML: one LineString of the track (WGS-84 longitude, latitude, ellipsoidal height as
"absolute" altitude), for Google Earth and similar viewers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

__all__ = ["write_pos", "write_kml", "best_suffix"]


Track = tuple[np.ndarray, np.ndarray, np.ndarray]


def best_suffix(ds: xr.Dataset, suffix: str | None = None) -> str:
    """``suffix``, or the solution's best one (``"_smoothed"`` when smoothed) when None."""
    return ds.attrs.get("best", "") if suffix is None else suffix


def _track(ds: xr.Dataset, suffix: str, position: Track | None) -> Track:
    if position is not None:
        return position
    return ds["lat" + suffix].values, ds["lon" + suffix].values, ds["alt" + suffix].values


def write_pos(ds: xr.Dataset, path: str | Path, suffix: str | None = None, *, position: Track | None = None,
              point: str = "IMU") -> Path:
    """Write a solution as an RTKLIB ``.pos`` file.

    Parameters
    ----------
    ds : xarray.Dataset
        A solution of :func:`navsofe.ins.process`.
    path : str or Path
        The file to write.
    suffix : str, optional
        Which solution ("" forward, "_smoothed"); default the smoothed one if present.
    position : tuple of arrays, optional
        (lat, lon [rad], alt [m]) that replaces the solution's (e.g. the antenna's track).
    point : str
        What the position is of, written in the header.

    Returns
    -------
    Path
        The file written.
    """
    suffix = best_suffix(ds, suffix)
    path = Path(path)
    lat, lon, alt = _track(ds, suffix, position)
    sd = ds["sigma_pos" + suffix].values
    aided = ds["aided"].values if "aided" in ds else np.array([""] * len(lat))
    q = np.where([("gnss" in a) or ("pr" in a) for a in aided], 1, 5)
    t = ds["time"].values
    lines = [f"% program   : navsofe process ({ds.attrs.get('title', '')}, {'smoothed' if suffix else 'forward'})",
             "% height    : ellipsoidal; position of the " + point,
             "%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  "
             "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio    vn(m/s)    ve(m/s)    vu(m/s)"]
    ve, vn, vu = (ds[k + suffix].values for k in ("vel_east", "vel_north", "vel_up"))
    for i in range(len(lat)):
        ts = np.datetime_as_string(t[i], unit="ms").replace("-", "/").replace("T", " ")
        lines.append(f"{ts} {np.rad2deg(lat[i]):14.9f} {np.rad2deg(lon[i]):14.9f} {alt[i]:10.4f} {q[i]:3d} {0:3d} "
                     f"{sd[i, 1]:8.4f} {sd[i, 0]:8.4f} {sd[i, 2]:8.4f} {0:8.4f} {0:8.4f} {0:8.4f} {0:6.2f} {0:6.1f} "
                     f"{vn[i]:10.5f} {ve[i]:10.5f} {vu[i]:10.5f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_kml(ds: xr.Dataset, path: str | Path, suffix: str | None = None, *, position: Track | None = None) -> Path:
    """Write a track as a KML LineString.

    Parameters
    ----------
    ds : xarray.Dataset
        A solution of :func:`navsofe.ins.process`.
    path : str or Path
        The file to write.
    suffix : str, optional
        Which solution ("" forward, "_smoothed"); default the smoothed one if present.
    position : tuple of arrays, optional
        (lat, lon [rad], alt [m]) that replaces the solution's.

    Returns
    -------
    Path
        The file written.
    """
    suffix = best_suffix(ds, suffix)
    path = Path(path)
    lat, lon, alt = _track(ds, suffix, position)
    coords = "\n".join(f"{np.rad2deg(b):.9f},{np.rad2deg(a):.9f},{h:.3f}" for a, b, h in zip(lat, lon, alt, strict=True))
    name = ds.attrs.get("title", "navsofe solution")
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2">
<Document><name>{name}</name>
<Style id="track"><LineStyle><color>ff0000ff</color><width>3</width></LineStyle></Style>
<Placemark><name>{name} ({'smoothed' if suffix else 'forward'})</name><styleUrl>#track</styleUrl>
<LineString><altitudeMode>absolute</altitudeMode><coordinates>
{coords}
</coordinates></LineString></Placemark>
</Document></kml>
""")
    return path

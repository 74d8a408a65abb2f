"""Restart files (seed §3.2.2): a run started from another run's saved final covariance
continues exactly as the same two phases chained as stages in one run."""

import textwrap

import numpy as np

import navsofe
from navsofe.scenarios.loader import library_dir

ALIGN = textwrap.dedent("""
    [scenario]
    name = "align"
    [time]
    duration = "480 s"
    output_interval = "60 s"
    [truth]
    model = "ln93"
    [truth.options]
    latitude_deg = 32.776666666666667
    [[measurements]]
    name = "vel_x"
    type = "state"
    period = "2 s"
    states = "ins.dV_x"
    R = "0.02 ft^2/s^2"
    [[measurements]]
    name = "vel_y"
    type = "state"
    period = "2 s"
    states = "ins.dV_y"
    R = "0.02 ft^2/s^2"
    [run]
    save_restart = true
""")

NAV = textwrap.dedent("""
    [scenario]
    name = "nav"
    [time]
    start = "480 s"
    duration = "3600 s"
    step = "20 s"
    output_interval = "60 s"
    [truth]
    model = "ln93"
    [truth.options]
    latitude_deg = 32.776666666666667
    [initial]
    restart = "align.nc"
""")


def test_restart_equals_chained_stages(tmp_path):
    (tmp_path / "align.toml").write_text(ALIGN)
    (tmp_path / "nav.toml").write_text(NAV)
    navsofe.run(tmp_path / "align.toml", out=tmp_path / "align.nc", progress=False)
    nav = navsofe.run(tmp_path / "nav.toml", progress=False)
    chained = navsofe.run(library_dir() / "ln93-static-nav.toml", progress=False)
    for t in (480.0 + 600.0, 480.0 + 3600.0):
        a = nav.sel(time=t)
        b = chained.sel(time=t)
        for v in ("sigma_lat_error", "sigma_lon_error", "sigma_tilt_east", "sigma_azimuth_error"):
            assert np.isclose(float(a[v]), float(b[v]), rtol=1e-6), (v, t)
    assert "restart_p_tt" in navsofe.io.results.read_results(tmp_path / "align.nc")

"""``prepend_hold``: the rest period before a profile, as one indexed selection."""

import numpy as np
import xarray as xr

from navsofe.scenarios.loader import prepend_hold
from navsofe.trajectory.generator import generate_profile


def test_prepend_hold_equals_concatenated_copies():
    ds = generate_profile("fighter-45n", rate=1.0, imu_rate=1.0).isel(time=slice(0, 50))
    out = prepend_hold(ds, 7.0)
    body = ds.drop_vars([v for v in ds.data_vars if "time_imu" in ds[v].dims] + ["time_imu"])
    ref = xr.concat([body.isel(time=[0])] * 7 + [body], dim="time")  # the brute-force reference
    assert out.sizes["time"] == 57
    np.testing.assert_array_equal(out["time"].values, np.arange(57.0))
    assert out["time"].attrs.get("units") == "s"
    for name in body.data_vars:
        np.testing.assert_array_equal(out[name].values, ref[name].values, err_msg=name)
        assert out[name].dtype == ref[name].dtype
    assert out.attrs["prepend_hold_s"] == 7.0

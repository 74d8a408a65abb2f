"""``navsofe report``: one self-contained HTML page, rendered in a real browser (headless Chromium).

``.ci/run`` installs Chromium from the Debian packages when it is missing and then sets
``NAVSOFE_REQUIRE_BROWSER=1``, so that in CI the browser test runs and cannot skip; elsewhere
it skips, saying so, when no Chromium is installed.
"""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

import navsofe
from navsofe.cli.main import main
from navsofe.plotting.report import to_toml


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    navsofe.run("demo", out=d / "run.nc", progress=False)
    navsofe.sweep("demo", {"measurements[range].R": "1,16 m^2"}, workers=1, out=d / "sweep.nc", progress=False)
    assert main(["budget", "demo", "--out", str(d / "budget.nc"), "--no-progress"]) == 0
    out = d / "report.html"
    assert main(["report", str(d / "run.nc"), str(d / "sweep.nc"), str(d / "budget.nc"), "--out", str(out)]) == 0
    return out


def test_the_page_holds_everything_and_needs_no_network(report):
    text = report.read_text()
    assert "http://" not in text and "https://" not in text and "<link" not in text
    for words in ("the scenario file demo.toml", "navsofe_version", "machine", "horizontal_error_east",
                  "sweep_measurements_range_R", "measurement:range", "share of the variance",
                  'class="sweep"', 'class="budget"', 'class="derived"', "σ plots"):
        assert words in text, words
    imgs = re.findall(r'<img alt="[^"]*" src="data:image/png;base64,', text)
    assert len(imgs) >= 6
    # a budget table per derived output (navsofe budget's own table): sorted, shares summing to 100 %
    tables = re.findall(r'<table class="budget">.*?</table>', text, re.S)
    assert len(tables) == 2
    shares = [float(x) for x in re.findall(r"<td>([0-9.e+-]+)</td></tr>", tables[0])]
    assert shares == sorted(shares, reverse=True) and sum(shares) == pytest.approx(100.0)
    assert len(re.findall(r'<img alt="(sandpile|bars) horizontal_error_', text)) == 4


def test_a_bad_file_is_one_line_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing.nc"), "--out", str(tmp_path / "r.html")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_specification_back_to_toml_round_trips():
    import tomllib

    spec = {"a": 1, "t": {"x": "50 s", "y": [1, 2.5], "q": {"z": True}},
            "m": [{"name": "p", "R": "1 m^2"}, {"name": "d", "o": {"k": "v"}}], "s": {"gps.clock": "1 m"}}
    assert tomllib.loads(to_toml(spec)) == spec


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def test_rendered_in_headless_chromium(report, tmp_path):
    exe = chromium()
    if exe is None:
        if os.environ.get("NAVSOFE_REQUIRE_BROWSER") == "1":
            pytest.fail("NAVSOFE_REQUIRE_BROWSER=1 but no chromium on PATH")
        pytest.skip("no chromium installed (.ci/run installs it: apt-get install chromium)")
    flags = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--virtual-time-budget=5000",
             f"--user-data-dir={tmp_path / 'profile'}"]
    url = report.resolve().as_uri()
    dom = subprocess.run([*flags, "--dump-dom", url], capture_output=True, text=True, timeout=120).stdout
    n_img = len(re.findall(r"<img ", dom))
    assert n_img >= 6 and f'data-images-loaded="{n_img}"' in dom  # every image decoded by the browser
    assert len(re.findall(r"<table", dom)) >= 5
    shot = tmp_path / "shot.png"
    subprocess.run([*flags, "--window-size=1200,3000", f"--screenshot={shot}", url], capture_output=True,
                   timeout=120)
    import matplotlib.image

    px = matplotlib.image.imread(shot)[..., :3]
    assert px.shape[:2] == (3000, 1200)
    ink = np.mean(np.any(px < 0.9, axis=-1))  # the share of pixels that are not (near) white
    assert ink > 0.03 and px.std() > 0.05

"""Start-up: ``navsofe --help`` and ``navsofe scenarios`` import no numerical library.

The subcommands import what they need when they run, so the parser and the scenario list
answer in a few tenths of a second (docs/benchmarks.md, "Start-up"). Checked in a fresh
interpreter by the modules it ends up holding, not by timing.
"""

import json
import subprocess
import sys

import pytest

HEAVY = ("numpy", "xarray", "numba", "scipy", "matplotlib", "pandas", "h5py", "netCDF4", "dask")

_PROBE = """
import json, sys
from navsofe.cli.main import main
try:
    main({argv!r})
except SystemExit:
    pass
heavy = sorted({{m.split(".")[0] for m in sys.modules}} & set({heavy!r}))
print("MODULES=" + json.dumps(heavy), file=sys.stderr)
"""


@pytest.mark.parametrize("argv", [["--help"], ["scenarios"], ["run", "--help"], ["process", "--help"]])
def test_help_and_scenario_list_import_no_numerical_library(argv):
    out = subprocess.run([sys.executable, "-c", _PROBE.format(argv=argv, heavy=HEAVY)], capture_output=True,
                         text=True, timeout=120)
    line = [ln for ln in out.stderr.splitlines() if ln.startswith("MODULES=")]
    assert line, out.stderr
    assert json.loads(line[0][len("MODULES="):]) == [], f"navsofe {' '.join(argv)} imported them"
    assert out.stdout.strip()

"""Layers point one way (README "Layout"): the engine imports no model, io, gnss, ins,
plotting or cli (nor anything else above it); models import no io, plotting or cli (nor
trajectory: the LN-93 vertical channel both use is the top-level navsofe.ln93_vertical); io
imports no model (nor gnss: GPS time is the top-level navsofe.gpstime); gnss imports no io;
trajectory imports no model.

Every import statement counts, those inside functions too, absolute or relative (read from the
source with ast). The checker is shown to catch a violation on a synthetic package tree.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import navsofe

SRC = Path(navsofe.__file__).parent

#: package -> the navsofe subpackages (or top-level modules) it must not import
RULES = {
    "estimation": {"models", "io", "gnss", "ins", "plotting", "cli",
                   "runner", "scenarios", "trajectory", "analysis"},
    "models": {"io", "plotting", "cli", "trajectory"},
    "io": {"models", "gnss"},
    "gnss": {"io"},
    "trajectory": {"models"},
}


def imported_subpackages(root: Path, package: str) -> dict[str, set[str]]:
    """The navsofe subpackages imported by each module of ``root/package`` ({module: names});
    ``root`` is the navsofe package folder."""
    out: dict[str, set[str]] = {}
    for f in sorted((root / package).rglob("*.py")):
        mod_parts = ["navsofe", *f.relative_to(root).with_suffix("").parts]
        if mod_parts[-1] == "__init__":
            mod_parts = mod_parts[:-1] + ["__init__"]  # its package is the folder itself
        names: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:  # relative: resolve against this module's package
                    base = mod_parts[:-node.level]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                # from navsofe import x / from . import x: x may itself be a subpackage
                targets = [f"{module}.{a.name}" for a in node.names] if module in ("navsofe", "") else [module]
            else:
                continue
            for t in targets:
                parts = t.split(".")
                if parts[0] == "navsofe" and len(parts) > 1:
                    names.add(parts[1])
        out["/".join(mod_parts)] = names
    return out


def violations(root: Path, package: str, forbidden: set[str]) -> dict[str, list[str]]:
    return {m: sorted(n & forbidden) for m, n in imported_subpackages(root, package).items() if n & forbidden}


@pytest.mark.parametrize("package", sorted(RULES))
def test_layer_imports(package):
    bad = violations(SRC, package, RULES[package])
    assert not bad, f"{package} must not import {sorted(RULES[package])}: {bad}"


def test_the_checker_sees_lazy_and_relative_imports():
    found = imported_subpackages(SRC, "models")
    assert "gnss" in found["navsofe/models/gps/__init__"]  # a lazy import inside a function
    assert "models" in found["navsofe/models/gps/__init__"]  # from . import parameters


@pytest.mark.parametrize(("package", "source", "caught"), [
    ("estimation", "def f():\n    from navsofe.models.base import LinearMeasurement\n", "models"),
    ("estimation", "import navsofe.plotting.results\n", "plotting"),
    ("estimation", "from navsofe import cli\n", "cli"),
    ("models", "from ... import io\n", "io"),
    ("models", "from ...io.almanac import read_yuma\n", "io"),
    ("io", "def g():\n    import navsofe.models.gps\n", "models"),
    ("io", "from navsofe.gnss.ephemeris import BroadcastEphemeris\n", "gnss"),
])
def test_a_violation_fails(tmp_path, package, source, caught):
    """Each rule on a synthetic tree: one module breaking it is reported, its neighbour is not."""
    root = tmp_path / "navsofe"
    sub = root / package / "sub"
    sub.mkdir(parents=True)
    (root / package / "__init__.py").write_text("")
    (root / package / "ok.py").write_text("import numpy\nfrom navsofe import errors\nfrom navsofe.units import to_si\n")
    (sub / "bad.py").write_text(source)
    bad = violations(root, package, RULES[package])
    assert bad == {f"navsofe/{package}/sub/bad": [caught]}

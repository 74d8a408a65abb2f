"""The public API: every subpackage lists its public names in ``__all__``, every public function
has a numpydoc docstring (Parameters and Returns sections), and the API reference is generated
from them offline (pdoc, docs/api.py)."""

from __future__ import annotations

import importlib
import inspect
import re
import runpy
from pathlib import Path

import pytest

import navsofe

SRC = Path(navsofe.__file__).parent
ROOT = SRC.parents[1]
SUBPACKAGES = sorted(".".join(("navsofe", *p.parent.relative_to(SRC).parts)) for p in SRC.rglob("__init__.py"))
PARAMETERS = re.compile(r"^\s*Parameters\s*\n\s*-{3,}", re.M)
RETURNS = re.compile(r"^\s*(Returns|Yields)\s*\n\s*-{3,}", re.M)


def numpydoc_gaps(obj) -> list[str]:
    """What a public object's docstring lacks: a docstring; for a function with parameters a
    Parameters section, for one that returns a value a Returns (or Yields) section."""
    doc = inspect.getdoc(obj) or ""
    if not doc:
        return ["no docstring"]
    if inspect.isclass(obj) or not inspect.isfunction(inspect.unwrap(obj)):
        return []
    sig = inspect.signature(obj)
    gaps = []
    if any(p not in ("self", "cls") for p in sig.parameters) and not PARAMETERS.search(doc):
        gaps.append("no Parameters section")
    if sig.return_annotation not in ("None", None) and not RETURNS.search(doc):
        gaps.append("no Returns section")
    return gaps


def test_every_subpackage_lists_public_names_that_resolve():
    assert "navsofe.estimation" in SUBPACKAGES and "navsofe.models.gps" in SUBPACKAGES
    for name in SUBPACKAGES:
        mod = importlib.import_module(name)
        assert getattr(mod, "__all__", None), f"{name} has no __all__"
        for attr in mod.__all__:
            assert getattr(mod, attr) is not None, (name, attr)


def test_the_engine_api_the_engine_issue_promised():
    from navsofe.estimation import (  # noqa: F401
        combine_blocks,
        joseph_update,
        run_block,
        run_covariance,
        ud_factor,
        ud_propagate,
        ud_to_cov,
        ud_update,
    )


@pytest.mark.parametrize("package", SUBPACKAGES)
def test_public_functions_have_numpydoc_parameters_and_returns(package):
    mod = importlib.import_module(package)
    gaps = {a: g for a in mod.__all__ if (g := numpydoc_gaps(getattr(mod, a)))}
    assert not gaps, f"{package}: {gaps}"


def test_the_gap_finder_sees_missing_sections():
    def documented(x: float) -> float:
        """Twice x.

        Parameters
        ----------
        x : float
            A length [m].

        Returns
        -------
        float
            2 x [m].
        """
        return 2 * x

    def bare(x: float) -> float:
        """Twice x."""
        return 2 * x

    assert numpydoc_gaps(documented) == []
    assert numpydoc_gaps(bare) == ["no Parameters section", "no Returns section"]


def test_the_api_reference_builds_offline(tmp_path):
    api = runpy.run_path(str(ROOT / "docs" / "api.py"))
    pages = api["build"](tmp_path)
    names = {p.relative_to(tmp_path).as_posix() for p in pages}
    for sub in ("estimation", "gnss", "io", "models", "models/gps", "ins", "scenarios", "runner"):
        assert f"navsofe/{sub}.html" in names
    page = (tmp_path / "navsofe" / "estimation.html").read_text()
    assert "ud_factor" in page and "run_covariance" in page and "Parameters" in page

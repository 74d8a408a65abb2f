"""The study report: one self-contained HTML page for one or more navsofe files.

Per file: its provenance (navsofe version, machine, time, seed, mode, filter settings), the
scenario text (the scenario file itself when it is at hand and unchanged, else the stored
specification written back as TOML), and by kind of file:

* a run (covariance or Monte Carlo): the summary tables of ``navsofe info`` (derived outputs
  and states at the end of the run, measurement counts) and the sigma plots of ``navsofe plot``;
* a sweep (``navsofe sweep``): the end-time true and filter sigma of the derived outputs at every
  point, and the sweep plots;
* an error budget (``navsofe budget``; its tables and figures come from :mod:`navsofe.io.budget`
  and :mod:`navsofe.plotting.budget`):
  per derived output the table of sources (sigma contribution, share of the variance) at the
  last time, the sandpile and the bar chart.

Images are PNGs embedded as ``data:`` URIs and the style sheet is inline: the page needs no
network and no Python. A small script counts the images the browser decoded
(``<body data-images-loaded=N>``), which the browser test reads from the rendered DOM.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import tempfile
import tomllib
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

PROVENANCE = ("scenario", "mode", "navsofe_version", "machine", "created", "seed", "runs", "batch",
              "filter_update", "filter_precision", "filter_linearization", "filter_path", "covariance_path",
              "run_time_s", "sweep_keys", "sweep_points", "sweep_workers", "scenario_source")

CSS = """
body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1100px;color:#222;
background:#fff;line-height:1.35}
h1{border-bottom:2px solid #345;padding-bottom:.2em}h2{margin-top:2em;border-bottom:1px solid #aaa}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em}
th,td{border:1px solid #bbb;padding:.2em .5em;text-align:right}th{background:#e8edf3}
td.l,th.l{text-align:left}pre{background:#f5f5f5;border:1px solid #ddd;padding:.6em;overflow-x:auto;
font-size:.8em;max-height:40em}img{max-width:100%;border:1px solid #ddd;margin:.4em 0}
.note{color:#555;font-size:.85em}
"""

SCRIPT = """
window.addEventListener('load',function(){var n=0;var im=document.images;
for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0){n++;}}
document.body.setAttribute('data-images-loaded',String(n));});
"""


# ---- small HTML pieces ---------------------------------------------------------------------------
def _e(x) -> str:
    return html.escape(str(x))


def _num(v) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return _e(v)
    return "" if math.isnan(f) else f"{f:.6g}"


def table(head: list[str], rows: list[list], left: int = 1, cls: str = "") -> str:
    """An HTML table; the first ``left`` columns are text (left-aligned), the rest numbers."""
    h = "".join(f'<th class="l">{_e(c)}</th>' if i < left else f"<th>{_e(c)}</th>" for i, c in enumerate(head))
    body = []
    for r in rows:
        cells = "".join(f'<td class="l">{_e(c)}</td>' if i < left else f"<td>{_num(c)}</td>" for i, c in enumerate(r))
        body.append(f"<tr>{cells}</tr>")
    c = f' class="{cls}"' if cls else ""
    return f"<table{c}><thead><tr>{h}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def png_uri(data: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def figure_img(fig, alt: str) -> str:
    """A matplotlib figure as an embedded ``<img>`` (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return f'<img alt="{_e(alt)}" src="{png_uri(buf.getvalue())}">'


def file_imgs(files: list[Path]) -> str:
    return "\n".join(f'<figure><img alt="{_e(p.stem)}" src="{png_uri(p.read_bytes())}"></figure>' for p in files)


# ---- the scenario text ---------------------------------------------------------------------------
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v), ensure_ascii=False)


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def to_toml(spec: dict, prefix: str = "") -> str:
    """A parsed scenario written back as TOML (tables, arrays of tables, scalars, arrays)."""
    lines, subs = [], []
    for k, v in spec.items():
        if isinstance(v, dict):
            subs.append(("table", k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            subs.append(("array", k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = "\n".join(lines)
    for kind, k, v in subs:
        name = f"{prefix}{_toml_key(k)}"
        items = [v] if kind == "table" else v
        for item in items:
            head = f"[{name}]" if kind == "table" else f"[[{name}]]"
            out += ("\n\n" if out else "") + head + "\n" + to_toml(item, name + ".")
    return out.strip()


def scenario_text(ds: xr.Dataset) -> tuple[str, str]:
    """(text, where it came from): the scenario file when it exists and parses to the stored
    specification, else the specification as TOML."""
    raw = ds.attrs.get("scenario_spec")
    spec = None
    if raw:
        try:
            spec = json.loads(raw)
        except ValueError:
            spec = None
    src = ds.attrs.get("scenario_source")
    if src and Path(src).is_file():
        text = Path(src).read_text(encoding="utf-8", errors="replace")
        try:
            same = spec is None or json.loads(json.dumps(tomllib.loads(text), sort_keys=True, default=str)) == spec
        except tomllib.TOMLDecodeError:
            same = False
        if same:
            return text, f"the scenario file {Path(src).name}"
    if spec is not None:
        return to_toml(spec), "the specification stored in the file, written as TOML"
    return "", ""


# ---- kinds of files -----------------------------------------------------------------------------
def kind_of(ds: xr.Dataset) -> str:
    if ds.attrs.get("navsofe_kind") == "sweep" or "sweep_dims" in ds.attrs:
        return "sweep"
    if "source" in ds.dims and any(str(k).startswith("budget_") for k in ds.data_vars):
        return "budget"
    if "state" in ds.coords:
        return "run"
    return "other"


def _derived(ds: xr.Dataset) -> list[str]:
    return sorted(k[len("sigma_filter_"):] for k in ds.data_vars if k.startswith("sigma_filter_"))


def summary_tables(ds: xr.Dataset) -> str:
    """The tables of ``navsofe info``: derived outputs and states at the end, measurement counts."""
    mc = ds.attrs.get("mode") == "montecarlo" or "error_std" in ds
    parts = []
    t = ds["time"].values
    parts.append(f'<p class="note">time {t[0]:g} .. {t[-1]:g} s, {len(t)} outputs; values at the end of the run '
                 f"(t = {t[-1]:g} s)</p>")
    derived = _derived(ds)
    if derived:
        head = ["derived output", "unit"] + (["sigma_filter", "std", "mean"] if mc else ["sigma_true", "sigma_filter"])
        rows = []
        for d in derived:
            unit = ds[f"sigma_filter_{d}"].attrs.get("units", "")
            if mc:
                rows.append([d, unit, ds[f"sigma_filter_{d}"].values[-1], ds[f"std_{d}"].values[-1],
                             ds[f"mean_{d}"].values[-1]])
            else:
                rows.append([d, unit, ds[f"sigma_{d}"].values[-1], ds[f"sigma_filter_{d}"].values[-1]])
        parts.append(table(head, rows, left=2, cls="derived"))
    cols = ("sigma_filter", "error_std", "error_mean") if mc else ("sigma_filter", "sigma_true")
    names = [str(s) for s in ds["state"].values]
    units = [str(u) for u in ds["state_units"].values]
    rows = [[n, u] + [ds[c].values[-1, i] for c in cols] for i, (n, u) in enumerate(zip(names, units, strict=True))]
    parts.append("<details><summary>states at the end of the run</summary>"
                 + table(["state", "unit", *[c + " (end)" for c in cols]], rows, left=2, cls="states") + "</details>")
    if "update" in ds.dims and ds.sizes["update"] and "update_type" in ds:
        types = ds["update_type"].values.astype(str)
        rej = ds["rejected"].values if "rejected" in ds else np.zeros(len(types))
        rows = [[ty, int((types == ty).sum()), int(np.sum(rej[types == ty]))] for ty in sorted(set(types.tolist()))]
        parts.append(table(["measurement", "scalar updates", "rejected"], rows, cls="measurements"))
    return "\n".join(parts)


def run_section(ds: xr.Dataset) -> str:
    from navsofe.plotting.results import plot_results

    with tempfile.TemporaryDirectory() as tmp:
        files = plot_results(ds, tmp)
        imgs = file_imgs(files)
    return ("<h3>Summary</h3>" + summary_tables(ds) + "<h3>σ plots</h3>"
            + '<p class="note">true σ solid, filter σ dashed (Monte Carlo: mean error ± ensemble std and '
              "± filter σ)</p>" + imgs)


def sweep_section(ds: xr.Dataset) -> str:
    from navsofe.io.sweep import end_sigma_table, sweep_dims
    from navsofe.plotting.sweep import plot_sweep

    head, rows = end_sigma_table(ds)
    with tempfile.TemporaryDirectory() as tmp:
        imgs = file_imgs(plot_sweep(ds, tmp))
    return ("<h3>End-time σ at every point</h3>" + table(head, rows, left=len(sweep_dims(ds)), cls="sweep")
            + "<h3>Sweep plots</h3>" + '<p class="note">true σ solid with dots, filter σ dashed: a dashed line '
              "below its solid line is an over-confident tuning</p>" + imgs)


def _budget_figures(ds: xr.Dataset, name: str) -> str:
    from navsofe.plotting.budget import bar_figure, sandpile_figure

    return figure_img(sandpile_figure(ds, name), f"sandpile {name}") + figure_img(bar_figure(ds, name), f"bars {name}")


def budget_section(ds: xr.Dataset) -> str:
    """The tables of ``navsofe info`` for a budget file (navsofe.io.budget) and its figures."""
    from navsofe.io.budget import budget_names, budget_table

    parts = []
    t_end = float(ds["time"].values[-1])
    for name in budget_names(ds) or sorted(str(k)[7:] for k in ds.data_vars if str(k).startswith("budget_")):
        unit = ds[f"sigma_{name}"].attrs.get("units", "") if f"sigma_{name}" in ds else ""
        rows = [[s, c, 100.0 * sh] for s, c, sh in budget_table(ds, name)]
        total = float(ds[f"sigma_{name}"].values[-1]) if f"sigma_{name}" in ds else float("nan")
        parts.append(f"<h4>{_e(name)}: true σ {_num(total)} {_e(unit)} at t = {t_end:g} s</h4>"
                     + table(["source", f"σ contribution [{unit}]", "share of the variance [%]"], rows,
                             cls="budget") + _budget_figures(ds, name))
    return "<h3>Error budget</h3>" + "\n".join(parts)


def provenance(ds: xr.Dataset, path: Path) -> str:
    rows = [["file", str(path.name)]]
    for k in PROVENANCE:
        if k in ds.attrs and str(ds.attrs[k]) != "":
            rows.append([k, str(ds.attrs[k])])
    return table(["attribute", "value"], rows, left=2, cls="provenance")


def file_section(path: Path, ds: xr.Dataset, n: int) -> str:
    kind = kind_of(ds)
    text, origin = scenario_text(ds)
    body = [f'<h2 id="f{n}">{n}. {_e(path.name)}: {_e(ds.attrs.get("title", kind))}</h2>']
    desc = ds.attrs.get("scenario_description")
    if desc:
        body.append(f"<p>{_e(desc)}</p>")
    body.append("<h3>Provenance</h3>" + provenance(ds, path))
    if text:
        body.append(f'<h3>Scenario</h3><p class="note">{_e(origin)}</p><pre class="scenario">{_e(text)}</pre>')
    if kind == "run":
        body.append(run_section(ds))
    elif kind == "sweep":
        body.append(sweep_section(ds))
    elif kind == "budget":
        body.append(budget_section(ds))
    else:
        body.append('<p class="note">(not a results, sweep or budget file: provenance only)</p>')
    return "\n".join(body)


def build_report(files: list[str | Path], out: str | Path, title: str | None = None) -> Path:
    """Write the report of ``files`` (navsofe netCDF files) to ``out`` (HTML); returns the path."""
    from navsofe import __version__
    from navsofe.io.results import read_results

    paths = [Path(f) for f in files]
    dss = [read_results(p) for p in paths]
    title = title or "navsofe study report: " + ", ".join(p.name for p in paths)
    toc = "".join(f'<li><a href="#f{i + 1}">{_e(p.name)}</a> ({kind_of(d)})</li>'
                  for i, (p, d) in enumerate(zip(paths, dss, strict=True)))
    sections = [file_section(p, d, i + 1) for i, (p, d) in enumerate(zip(paths, dss, strict=True))]
    now = datetime.now(UTC).isoformat(timespec="seconds")
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{_e(title)}</title>'
            f"<style>{CSS}</style><script>{SCRIPT}</script></head>\n<body>\n<h1>{_e(title)}</h1>\n"
            f'<p class="note">written by navsofe {_e(__version__)} on {_e(now)}</p><ol>{toc}</ol>\n'
            + "\n".join(sections) + "\n</body></html>\n")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page, encoding="utf-8")
    return out

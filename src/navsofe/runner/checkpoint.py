"""Checkpoints of Monte Carlo studies: one file per finished block beside the output.

``OUT.nc.partial/manifest.json`` records what the study is (scenario, seed, runs, block
size); ``block_00012.npz`` holds the sums of block 12. ``--resume`` reloads the finished
blocks and runs only the missing ones; the result is identical to an uninterrupted run
because blocks are combined in block order.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import fields
from pathlib import Path

import numpy as np

from navsofe.errors import UserError
from navsofe.estimation.montecarlo import BlockResult


class Checkpoint:
    """Checkpoints of a Monte Carlo study: each finished block saved in ``<out>.partial/``.

    Parameters
    ----------
    out : str or Path
        The study's results file; the checkpoints sit beside it.
    manifest : dict
        What identifies the study (scenario, seed, runs, blocks): a resumed study must match it.
    resume : bool
        Keep the blocks already saved (else they are removed).

    Raises
    ------
    navsofe.errors.UserError
        Resuming a study whose manifest differs (the message names the differing keys).
    """

    def __init__(self, out: str | Path, manifest: dict, resume: bool) -> None:
        self.dir = Path(str(out) + ".partial")
        self.manifest = manifest
        mpath = self.dir / "manifest.json"
        if self.dir.exists() and not resume:
            shutil.rmtree(self.dir)
        if resume and mpath.exists():
            old = json.loads(mpath.read_text())
            if old != manifest:
                diff = sorted(k for k in set(old) | set(manifest) if old.get(k) != manifest.get(k))
                raise UserError(f"{self.dir}: cannot resume, the study differs in {', '.join(diff)}")
        self.dir.mkdir(parents=True, exist_ok=True)
        mpath.write_text(json.dumps(manifest, indent=1, sort_keys=True))

    def _path(self, block: int) -> Path:
        return self.dir / f"block_{block:05d}.npz"

    def done(self) -> dict[int, BlockResult]:
        out = {}
        for p in sorted(self.dir.glob("block_*.npz")):
            try:
                out[int(p.stem.split("_")[1])] = load_block(p)
            except (OSError, ValueError, KeyError):
                p.unlink(missing_ok=True)  # a block cut short while being written: run it again
        return out

    def save(self, res: BlockResult) -> None:
        path = self._path(res.block)
        tmp = path.with_name(path.stem + ".tmp.npz")
        save_block(res, tmp)
        tmp.replace(path)

    def finish(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def save_block(res: BlockResult, path: Path) -> None:
    arrays = {}
    for f in fields(res):
        v = getattr(res, f.name)
        if f.name == "derived":
            for name, triple in v.items():
                for i, a in enumerate(triple):
                    arrays[f"derived__{name}__{i}"] = a
        elif v is not None:
            arrays[f.name] = np.asarray(v)
    np.savez(path, **arrays)


def load_block(path: Path) -> BlockResult:
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    derived: dict[str, list] = {}
    for k in [k for k in data if k.startswith("derived__")]:
        _, name, i = k.split("__")
        derived.setdefault(name, [None, None, None])[int(i)] = data.pop(k)
    kw = {f.name: data.get(f.name) for f in fields(BlockResult) if f.name != "derived"}
    kw["block"] = int(kw["block"])
    kw["n_runs"] = int(kw["n_runs"])
    return BlockResult(derived={k: tuple(v) for k, v in derived.items()}, **kw)

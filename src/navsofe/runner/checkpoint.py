"""Checkpoints of Monte Carlo studies: one file per finished block beside the output.

``OUT.nc.partial/manifest.json`` records what the study is (scenario and its hash, seed, runs,
block size, filter); the folder belongs to that study alone. ``block_00012.npz`` holds the
sums of block 12. ``--resume`` reloads the finished blocks and runs only the missing ones; the result is identical to an uninterrupted run
because blocks are combined in block order.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from dataclasses import fields
from pathlib import Path

import numpy as np

from navsofe.errors import UserError
from navsofe.estimation.montecarlo import BlockResult


class Checkpoint:
    """Checkpoints of a Monte Carlo study: each finished block saved in ``<out>.partial/``.

    The folder belongs to the study whose manifest it holds: the first study to write its
    manifest claims it (an exclusive ``os.link``, so two studies started at once cannot both
    claim it), and any other study pointed at it is refused until the folder is removed. The
    same study without ``resume`` starts over (its old blocks are removed). Every block is
    written to a temporary file of a name unique to the process and renamed into place, so
    concurrent writers never share a temporary file.

    Parameters
    ----------
    out : str or Path
        The study's results file; the checkpoints sit beside it.
    manifest : dict
        What identifies the study (scenario and its hash, seed, runs, blocks, filter).
    resume : bool
        Keep the blocks already saved (else they are removed).
    block_type : type, optional
        The dataclass of a block's sums (default ``BlockResult``; a filter chain's
        :class:`~navsofe.estimation.chain.ChainBlockResult`).

    Raises
    ------
    navsofe.errors.UserError
        The folder holds the checkpoints of another study (the message names the differing
        keys), also when resuming.
    """

    def __init__(self, out: str | Path, manifest: dict, resume: bool, block_type: type = BlockResult) -> None:
        self.dir = Path(str(out) + ".partial")
        self.block_type = block_type
        self.manifest = manifest
        self.dir.mkdir(parents=True, exist_ok=True)
        old = self._claim()
        if old is not None and old != manifest:
            diff = sorted(k for k in set(old) | set(manifest) if old.get(k) != manifest.get(k))
            what = "cannot resume, the study differs" if resume else "it holds the checkpoints of another study"
            raise UserError(f"{self.dir}: {what} (in {', '.join(diff)}); remove the folder to start this "
                            "study, or write to another --out")
        if not resume:
            for p in self.dir.glob("block_*.npz"):
                p.unlink(missing_ok=True)

    def _tmp(self, name: str) -> Path:
        """A temporary name in the folder unique to this process and call (hidden, so that the
        block glob never sees it)."""
        return self.dir / f".{name}.{os.getpid()}-{uuid.uuid4().hex[:12]}.tmp"

    def _claim(self) -> dict | None:
        """Write the manifest unless the folder has one; return the one it had (None: claimed now)."""
        mpath = self.dir / "manifest.json"
        tmp = self._tmp("manifest")
        tmp.write_text(json.dumps(self.manifest, indent=1, sort_keys=True))
        try:
            os.link(tmp, mpath)  # atomic, and fails when the manifest exists
            return None
        except FileExistsError:
            pass
        except OSError:  # a file system without hard links: exclusive creation instead
            try:
                with open(mpath, "x") as fh:
                    fh.write(tmp.read_text())
                return None
            except FileExistsError:
                pass
        finally:
            tmp.unlink(missing_ok=True)
        try:
            old = json.loads(mpath.read_text())
        except (OSError, ValueError):
            raise UserError(f"{mpath}: unreadable checkpoint manifest; remove {self.dir} to start over") from None
        return old if isinstance(old, dict) else {"manifest": old}

    def _path(self, block: int) -> Path:
        return self.dir / f"block_{block:05d}.npz"

    def done(self) -> dict[int, BlockResult]:
        out = {}
        for p in sorted(self.dir.glob("block_*.npz")):
            try:
                out[int(p.stem.split("_")[1])] = load_block(p, self.block_type)
            except (OSError, ValueError, KeyError):
                p.unlink(missing_ok=True)  # a block cut short while being written: run it again
        return out

    def save(self, res: BlockResult) -> None:
        path = self._path(res.block)
        self.dir.mkdir(parents=True, exist_ok=True)  # a concurrent run of this study may have finished
        tmp = self._tmp(path.stem).with_suffix(".npz")
        try:
            save_block(res, tmp)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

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


def load_block(path: Path, block_type: type = BlockResult):
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    derived: dict[str, list] = {}
    for k in [k for k in data if k.startswith("derived__")]:
        _, name, i = k.split("__")
        derived.setdefault(name, [None, None, None])[int(i)] = data.pop(k)
    names = [f.name for f in fields(block_type)]
    kw = {n: data.get(n) for n in names if n != "derived"}
    kw["block"] = int(kw["block"])
    kw["n_runs"] = int(kw["n_runs"])
    if "derived" in names:
        kw["derived"] = {k: tuple(v) for k, v in derived.items()}
    return block_type(**kw)

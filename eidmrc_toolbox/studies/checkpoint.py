"""Checkpoint folders: finished blocks of a long run as ``.npz`` files plus a JSON manifest.

A folder holds ``manifest.json`` (what was run: the kind of study, the seed, the
options and a fingerprint of everything that determines the numbers) and one
``block_NNNNN.npz`` per finished block, each written to a temporary name and
renamed, so a killed run leaves only whole blocks. Resuming checks the
manifest against the new run (a different seed, option or system is an error,
never a silently mixed result), loads the finished blocks and computes only
the others; the blocks are merged in block order either way, so a resumed run
equals an uninterrupted one bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["CheckpointFolder", "fingerprint"]

_MANIFEST = "manifest.json"
_FORMAT = 1


def fingerprint(*objects) -> str:
    """SHA-256 of the pickled ``objects`` (arrays, dataclasses, signals): what fixes the result.

    Parameters
    ----------
    *objects
        Everything the numbers of a run depend on.

    Returns
    -------
    str
        Hex digest.
    """
    return hashlib.sha256(pickle.dumps(objects, protocol=4)).hexdigest()


def _flatten(block: dict) -> dict[str, np.ndarray]:
    """``{"mean": {"e": a}, "n": 3}`` -> ``{"mean/e": a, "n": array(3)}``."""
    flat: dict[str, np.ndarray] = {}
    for key, value in block.items():
        if isinstance(value, dict):
            flat[f"{key}/"] = np.zeros(0)  # keeps an empty group
            for sub, arr in value.items():
                flat[f"{key}/{sub}"] = np.asarray(arr)
        else:
            flat[key] = np.asarray(value)
    return flat


def _unflatten(flat) -> dict:
    block: dict = {}
    for key in flat.files:
        arr = flat[key]
        if "/" in key:
            group, sub = key.split("/", 1)
            entries = block.setdefault(group, {})
            if sub:
                entries[sub] = arr
        else:
            block[key] = arr.item() if arr.ndim == 0 else arr
    return block


class CheckpointFolder:
    """A results folder for one run: manifest plus finished blocks.

    Parameters
    ----------
    path : str or Path
        The folder (created if needed).
    manifest : dict
        JSON-serialisable description of the run; must contain ``"fingerprint"``.
    n_blocks : int
        Number of blocks of the run.
    resume : bool
        Reuse the finished blocks of an earlier run with the same manifest. Without
        it, a folder that already holds a run is an error (nothing is overwritten).

    Raises
    ------
    InputError
        The folder holds another run (different manifest), or a run while
        ``resume`` is false, or it cannot be created.
    """

    def __init__(self, path, manifest: dict, n_blocks: int, *, resume: bool = False):
        self.path = Path(path)
        self.n_blocks = int(n_blocks)
        self.manifest = {"format": _FORMAT, **manifest, "n_blocks": self.n_blocks}
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(
                f"cannot create checkpoint folder {self.path}: {exc}", argument="checkpoint"
            ) from exc
        file = self.path / _MANIFEST
        if file.exists():
            if not resume:
                raise InputError(
                    f"{self.path} already holds a run; pass resume=True (CLI: --resume) to "
                    "continue it, or choose another folder",
                    argument="checkpoint",
                )
            try:
                old = json.loads(file.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise InputError(f"cannot read {file}: {exc}", argument="checkpoint") from exc
            new = json.loads(json.dumps(self.manifest))
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            if diff:
                raise InputError(
                    f"{self.path} holds a different run (differs in {', '.join(diff)}); resuming "
                    "it would mix results. Use the same options and seed, or another folder",
                    argument="checkpoint",
                )
        else:
            self._write_atomic(file, (json.dumps(self.manifest, indent=2) + "\n").encode())

    def _block_file(self, index: int) -> Path:
        return self.path / f"block_{index:05d}.npz"

    @staticmethod
    def _write_atomic(file: Path, data: bytes) -> None:
        tmp = file.with_name(file.name + ".tmp")
        tmp.write_bytes(data)
        os.replace(tmp, file)

    def finished(self) -> list[int]:
        """Indices of the blocks already on disk."""
        return [i for i in range(self.n_blocks) if self._block_file(i).exists()]

    def save(self, index: int, block: dict) -> None:
        """Write block ``index`` (a dict of arrays and dicts of arrays) atomically."""
        tmp = self._block_file(index).with_suffix(".tmp.npz")
        np.savez(tmp, **_flatten(block))  # type: ignore[arg-type]
        os.replace(tmp, self._block_file(index))

    def load(self, index: int) -> dict:
        """Block ``index`` as written by :meth:`save` (arrays bit for bit)."""
        with np.load(self._block_file(index)) as flat:
            return _unflatten(flat)

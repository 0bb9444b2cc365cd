"""Checkpoint folders: finished blocks of a long run as ``.npz`` files plus a JSON manifest.

A folder holds ``manifest.json`` (what was run: the kind of study, the seed, the
options and a fingerprint of everything that determines the numbers) and one
``block_NNNNN.npz`` per finished block, each written to a temporary name and
renamed, so a killed run leaves only whole blocks. Resuming checks the
manifest against the new run (a different seed, option or system is an error,
never a silently mixed result), loads the finished blocks and computes only
the others; the blocks are merged in block order either way, so a resumed run
equals an uninterrupted one bit for bit. Each block file also records the run's
fingerprint and its own index, so a block copied from another run (another
seed, say) or renamed is refused on loading, and a damaged block or manifest
is an :class:`~eidmrc_toolbox.errors.InputError` saying which file to delete.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np

from .._files import atomic_file, write_atomic
from .._json import json_ready
from ..errors import InputError

__all__ = ["CheckpointFolder", "fingerprint"]

_MANIFEST = "manifest.json"
_FORMAT = 2  # 2: block files carry the run's fingerprint and their index
_FINGERPRINT_KEY = "__fingerprint__"
_INDEX_KEY = "__block__"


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


def _unflatten(flat, skip=()) -> dict:
    block: dict = {}
    for key in flat.files:
        if key in skip:
            continue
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
        JSON-serialisable description of the run; must contain ``"fingerprint"``
        (a string).
    n_blocks : int
        Number of blocks of the run (positive).
    resume : bool
        Reuse the finished blocks of an earlier run with the same manifest. Without
        it, a folder that already holds a run is an error (nothing is overwritten).

    Raises
    ------
    InputError
        Invalid arguments; the folder holds another run (different manifest), or a
        run while ``resume`` is false, or it cannot be created; its manifest is
        damaged. :meth:`load` raises it for a damaged block or one of another run.
    """

    def __init__(self, path, manifest: dict, n_blocks: int, *, resume: bool = False):
        if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
            raise InputError(
                f"checkpoint must be a folder name (str or Path); got {path!r}",
                argument="checkpoint",
            )
        if (
            isinstance(n_blocks, bool)
            or not isinstance(n_blocks, (int, np.integer))
            or n_blocks < 1
        ):
            raise InputError(
                f"n_blocks must be a positive int; got {n_blocks!r}", argument="n_blocks"
            )
        if not isinstance(resume, bool):
            raise InputError(f"resume must be a bool; got {resume!r}", argument="resume")
        if not isinstance(manifest, dict) or not isinstance(manifest.get("fingerprint"), str):
            raise InputError(
                "manifest must be a dict with a 'fingerprint' string (see fingerprint()); "
                f"got {manifest!r}",
                argument="manifest",
            )
        self.path = Path(path)
        self.n_blocks = int(n_blocks)
        self.manifest = json_ready({"format": _FORMAT, **manifest, "n_blocks": self.n_blocks})
        try:
            text = json.dumps(self.manifest, indent=2, allow_nan=False) + "\n"
        except (TypeError, ValueError) as exc:
            raise InputError(
                f"manifest must be JSON-serialisable; {exc}",
                argument="manifest",
            ) from exc
        self.fingerprint: str = manifest["fingerprint"]
        file = self.path / _MANIFEST
        if self.path.exists() and not self.path.is_dir():
            raise InputError(
                f"checkpoint folder {self.path} is an existing file", argument="checkpoint"
            )
        if file.exists():
            if not resume:
                raise InputError(
                    f"{self.path} already holds a run; pass resume=True (CLI: --resume) to "
                    "continue it, or choose another folder",
                    argument="checkpoint",
                )
            old = read_manifest(self.path)
            new = json.loads(text)
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            if diff:
                hint = ""
                if "seed_entropy" in diff:
                    hint = (
                        f" (a run without a seed draws fresh entropy: pass seed="
                        f"{old.get('seed_entropy')} to resume that one)"
                    )
                raise InputError(
                    f"{self.path} holds a different run (differs in {', '.join(diff)}); resuming "
                    "it would mix results. Use the same options and seed, or another folder" + hint,
                    argument="checkpoint",
                )
            return
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(
                f"cannot create checkpoint folder {self.path}: {exc}", argument="checkpoint"
            ) from exc
        write_atomic(file, text.encode())

    def _block_file(self, index: int) -> Path:
        return self.path / f"block_{index:05d}.npz"

    def finished(self) -> list[int]:
        """Indices of the blocks already on disk."""
        return [i for i in range(self.n_blocks) if self._block_file(i).exists()]

    def _check_index(self, index) -> int:
        if (
            isinstance(index, bool)
            or not isinstance(index, (int, np.integer))
            or not 0 <= index < self.n_blocks
        ):
            raise InputError(
                f"block index must be an int in [0, {self.n_blocks}); got {index!r}",
                argument="index",
            )
        return int(index)

    def save(self, index: int, block: dict) -> None:
        """Write block ``index`` (a dict of arrays and dicts of arrays) atomically.

        The file also holds the run's fingerprint and ``index``, checked by :meth:`load`.
        """
        index = self._check_index(index)
        flat = _flatten(block)
        flat[_FINGERPRINT_KEY] = np.asarray(self.fingerprint)
        flat[_INDEX_KEY] = np.asarray(index)
        with atomic_file(self._block_file(index)) as f:
            np.savez(f, **flat)  # type: ignore[arg-type]

    def load(self, index: int) -> dict:
        """Block ``index`` as written by :meth:`save` (arrays bit for bit).

        Raises
        ------
        InputError
            The file is damaged (not a readable ``.npz`` of plain arrays), or was
            written by another run or for another block.
        """
        index = self._check_index(index)
        file = self._block_file(index)
        where = f"{file.name} in {self.path}"
        try:
            with np.load(file, allow_pickle=False) as flat:
                stamp = str(flat[_FINGERPRINT_KEY]) if _FINGERPRINT_KEY in flat.files else None
                number = int(flat[_INDEX_KEY]) if _INDEX_KEY in flat.files else None
                block = _unflatten(flat, skip=(_FINGERPRINT_KEY, _INDEX_KEY))
        except (
            OSError,
            ValueError,
            EOFError,
            KeyError,
            TypeError,
            AttributeError,
            zipfile.BadZipFile,
        ) as exc:
            raise InputError(
                f"{where} is corrupt ({type(exc).__name__}: {exc}); delete it to recompute",
                argument="checkpoint",
            ) from exc
        if stamp != self.fingerprint or number != index:
            what = "another run" if stamp != self.fingerprint else f"block {number}"
            raise InputError(
                f"{where} was written by {what}, not block {index} of this run; delete it to "
                "recompute",
                argument="checkpoint",
            )
        return block


def read_manifest(path) -> dict:
    """The manifest of checkpoint folder ``path`` (a JSON object).

    Raises
    ------
    InputError
        It cannot be read or is not a JSON object.
    """
    file = Path(path) / _MANIFEST
    try:
        old = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # JSONDecodeError, UnicodeDecodeError
        raise InputError(
            f"{_MANIFEST} in {path} is corrupt or unreadable ({exc}); delete {path} to start "
            "the run over",
            argument="checkpoint",
        ) from exc
    if not isinstance(old, dict):
        raise InputError(
            f"{_MANIFEST} in {path} is corrupt (not a JSON object); delete {path} to start the "
            "run over",
            argument="checkpoint",
        )
    return old

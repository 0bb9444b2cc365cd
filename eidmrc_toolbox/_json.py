"""Strict JSON for the toolbox's files: non-finite floats as "inf", "-inf" and "nan".

``json.dumps`` would write ``Infinity`` and ``NaN``, which strict parsers refuse;
every file the toolbox writes (designs, summaries, checkpoint manifests) goes
through :func:`json_ready` and is read back with :func:`from_json_ready`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["from_json_ready", "json_ready"]


def json_ready(value: Any) -> Any:
    """Tuples to lists, non-finite floats to ``"nan"``/``"inf"``/``"-inf"``, recursively."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return str(float(value))
    return value


def from_json_ready(value: Any) -> Any:
    """Undo :func:`json_ready` for the non-finite floats."""
    if isinstance(value, dict):
        return {k: from_json_ready(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_json_ready(v) for v in value]
    if value in ("inf", "-inf", "nan"):
        return float(value)
    return value

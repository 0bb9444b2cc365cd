"""Scenario files: a TOML description of plant, MRC, EID filter, signals and design.

A file has the tables ``[plant]``, ``[mrc]``, ``[eid]``, optional ``[scenario]``
(initial states, horizon, tracking mode, name), optional ``[signals]``
(``reference`` and ``disturbance`` as lists of channel specifications) and
optional ``[design]`` (keyword arguments of :func:`design_eid_mrc`). Unknown
keys are errors, so a typo never silently falls back to a default::

    [plant]
    A = [[-1.175, 0.9871], [-8.458, -0.8776]]
    B1 = [[-0.194, -0.0359], [-19.29, -3.803]]
    C = [[0.14, 0.1], [-1.0, 2.0]]
    AS = [[0.1, 0.2], [0.1, 0.2]]
    [plant.nonlinearity]
    kind = "linear_state_coupling"
    gain = 0.1
    source = 0
    direction = [1.0, 1.0]

    [mrc]
    period = 2.0
    cutoff = [250.0, 100.0]

    [eid]                       # or: cutoff = [100.0, 50.0] (EIDFilter.first_order)
    Ae = [[-101.0, 0.0], [0.0, -51.0]]
    Be = [[100.0, 0.0], [0.0, 50.0]]
    Ce = [[1.0, 0.0], [0.0, 1.0]]

    [[signals.reference]]
    kind = "sinusoid"
    amplitude = 0.5
    omega = 3.141592653589793

    [[signals.reference]]
    kind = "sinusoid"
    amplitude = 2.0
    omega = 3.141592653589793
    phase = 1.5707963267948966

    [[signals.disturbance]]
    kind = "ramp"
    slope = 2.9
    start = 15.0
    stop = 45.0

    [[signals.disturbance]]
    kind = "ramp"
    slope = 0.6
    start = 15.0
    stop = 45.0

    [scenario]
    x0 = [0.1, 0.2]
    t_final = 60.0
    tracking = "state"

    [design]
    gamma = 1e-6
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .design.options import DesignOptions
from .eid import EIDFilter
from .errors import InputError
from .gains import Gains
from .mrc import MRC
from .plant import LinearStateCoupling, StochasticPlant
from .scenario import Scenario
from .signals import Constant, Ramp, Signal, Sinusoid, Stack, Zero

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "ConfigError",
    "ScenarioConfig",
    "load_config",
    "load_gains",
    "loads_config",
    "parse_config",
    "scenario_to_toml",
]

_TABLES = {"plant", "mrc", "eid", "scenario", "signals", "design"}
_PLANT_KEYS = {"A", "B1", "C", "B2", "AS", "nonlinearity", "name"}
_MRC_KEYS = {"period", "cutoff"}
_EID_KEYS = {"Ae", "Be", "Ce", "cutoff", "leak", "gain"}
_SCENARIO_KEYS = {"x0", "xo0", "t_final", "tracking", "name"}
_SIGNAL_KEYS = {"reference", "disturbance"}
_CHANNEL_KINDS = {
    "sinusoid": (Sinusoid, {"amplitude", "omega", "phase", "offset"}),
    "ramp": (Ramp, {"slope", "start", "stop", "offset"}),
    "constant": (Constant, {"value"}),
    "zero": (None, set()),
}
#: Options a [design] table may set: the fields of ``DesignOptions`` (``tracking`` lives in
#: [scenario]). ``design.options`` imports no solver, so this costs no cvxpy import.
DESIGN_KEYS = set(DesignOptions.field_names()) - {"tracking"}


class ConfigError(InputError):
    """A scenario file is malformed: bad TOML, unknown keys or invalid values."""


@dataclass(frozen=True, eq=False)
class ScenarioConfig:
    """A parsed scenario file: the :class:`Scenario` and the design keyword arguments.

    Parameters
    ----------
    scenario : Scenario
        Plant, MRC, EID filter, signals, initial states, horizon and tracking
        mode from the ``[plant]``, ``[mrc]``, ``[eid]``, ``[signals]`` and
        ``[scenario]`` tables.
    design : dict of str to Any, optional
        Keyword arguments of :func:`~eidmrc_toolbox.design_eid_mrc` from the
        ``[design]`` table (empty when the file has none).
    """

    scenario: Scenario
    design: dict[str, Any] = field(default_factory=dict)


def _check_keys(
    where: str, table: Any, allowed: set[str], required: frozenset[str] | set[str] = frozenset()
) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table; got {type(table).__name__}", argument=where)
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown key(s) {unknown} in [{where}]; allowed: {sorted(allowed)}", argument=where
        )
    missing = sorted(required - set(table))
    if missing:
        raise ConfigError(f"missing key(s) {missing} in [{where}]", argument=where)


def _wrap(where: str, build, *args, **kwargs):
    """Re-raise a specification error as a ConfigError that says where in the file it is."""
    try:
        return build(*args, **kwargs)
    except ConfigError:
        raise
    except (InputError, TypeError) as exc:
        raise ConfigError(f"[{where}]: {exc}", argument=where) from exc


def _nonlinearity(spec: Any):
    _check_keys(
        "plant.nonlinearity",
        spec,
        {"kind", "gain", "source", "direction"},
        {"kind", "gain", "source", "direction"},
    )
    if spec["kind"] != "linear_state_coupling":
        raise ConfigError(
            f"plant.nonlinearity.kind must be 'linear_state_coupling'; got {spec['kind']!r} "
            "(other nonlinearities are Python callables: build the Scenario in code)",
            argument="plant.nonlinearity",
        )
    return LinearStateCoupling(spec["gain"], spec["source"], spec["direction"])


def _signal(where: str, spec: Any, dim: int) -> Signal:
    if not isinstance(spec, list) or not spec:
        raise ConfigError(f"{where} must be a non-empty list of channel tables", argument=where)
    channels = []
    for i, chan in enumerate(spec):
        name = f"{where}[{i}]"
        if not isinstance(chan, dict) or "kind" not in chan:
            raise ConfigError(f"{name} must be a table with a 'kind'", argument=where)
        kind = chan["kind"]
        if not isinstance(kind, str) or kind not in _CHANNEL_KINDS:
            raise ConfigError(
                f"{name}.kind must be one of {sorted(_CHANNEL_KINDS)}; got {kind!r}",
                argument=where,
            )
        cls, keys = _CHANNEL_KINDS[kind]
        _check_keys(name, chan, keys | {"kind"})
        args = {k: v for k, v in chan.items() if k != "kind"}
        channels.append(Zero(1) if cls is None else _wrap(name, cls, **args))
    sig = Stack(tuple(channels))
    if sig.dim != dim:
        raise ConfigError(f"{where} must have {dim} channels; got {sig.dim}", argument=where)
    return sig


def parse_config(data: dict[str, Any]) -> ScenarioConfig:
    """Build a :class:`ScenarioConfig` from an already-parsed TOML mapping.

    Parameters
    ----------
    data : dict of str to Any
        The mapping ``tomllib.loads`` returns for a scenario file: the tables
        ``plant``, ``mrc``, ``eid`` and optionally ``scenario``, ``signals``,
        ``design`` (see the module docstring).

    Returns
    -------
    ScenarioConfig

    Raises
    ------
    ConfigError
        Unknown or missing keys, or values the specifications reject.
    """
    _check_keys("top level", data, _TABLES, {"plant", "mrc", "eid"})
    p = data["plant"]
    _check_keys("plant", p, _PLANT_KEYS, {"A", "B1", "C"})
    plant_kw = {k: v for k, v in p.items() if k != "nonlinearity"}
    if "nonlinearity" in p:
        plant_kw["nonlinearity"] = _nonlinearity(p["nonlinearity"])
    plant = _wrap("plant", StochasticPlant, **plant_kw)

    _check_keys("mrc", data["mrc"], _MRC_KEYS, {"period", "cutoff"})
    mrc = _wrap("mrc", MRC, **data["mrc"])

    e = data["eid"]
    _check_keys("eid", e, _EID_KEYS)
    if "cutoff" in e or {"leak", "gain"} & set(e):
        if {"Ae", "Be", "Ce"} & set(e):
            raise ConfigError(
                "[eid] takes either cutoff (with leak, gain) or Ae, Be, Ce", argument="eid"
            )
        eid = _wrap("eid", EIDFilter.first_order, **e)
    else:
        _check_keys("eid", e, {"Ae", "Be", "Ce"}, {"Ae", "Be", "Ce"})
        eid = _wrap("eid", EIDFilter, **e)

    s = data.get("scenario", {})
    _check_keys("scenario", s, _SCENARIO_KEYS)
    tracking = s.get("tracking", "state")
    k = plant.n if tracking == "state" else plant.q
    sig = data.get("signals", {})
    _check_keys("signals", sig, _SIGNAL_KEYS)
    reference = _signal("signals.reference", sig["reference"], k) if "reference" in sig else None
    disturbance = (
        _signal("signals.disturbance", sig["disturbance"], plant.p)
        if "disturbance" in sig
        else None
    )
    scenario = _wrap(
        "scenario",
        Scenario,
        plant=plant,
        mrc=mrc,
        eid=eid,
        reference=reference,
        disturbance=disturbance,
        **s,
    )
    design = data.get("design", {})
    _check_keys("design", design, DESIGN_KEYS)
    return ScenarioConfig(scenario=scenario, design=dict(design))


def loads_config(text: str) -> ScenarioConfig:
    """Parse scenario TOML from a string (see :func:`load_config`).

    Parameters
    ----------
    text : str
        The TOML text of a scenario file (see the module docstring for its layout).

    Returns
    -------
    ScenarioConfig

    Raises
    ------
    ConfigError
        Invalid TOML or invalid content.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", argument="text") from exc
    except RecursionError as exc:
        raise ConfigError(
            "not usable TOML: arrays or tables nested too deeply", argument="text"
        ) from exc
    try:
        return parse_config(data)
    except RecursionError as exc:
        raise ConfigError("values nested too deeply", argument="text") from exc


def load_config(path: str | Path) -> ScenarioConfig:
    """Read a scenario TOML file (see the module docstring for its layout).

    Parameters
    ----------
    path : str or pathlib.Path
        The scenario file, UTF-8 encoded TOML.

    Returns
    -------
    ScenarioConfig

    Raises
    ------
    ConfigError
        The file is missing, is not valid TOML, or its content is invalid.
    """
    path = Path(path)
    text = _read_text(path, "scenario file")
    try:
        return loads_config(text)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}", argument=exc.argument) from exc


def _read_text(path: Path, what: str) -> str:
    """The UTF-8 text of ``path``; every failure is a one-line :class:`ConfigError`."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(f"cannot read {what} {path}: {reason}", argument="path") from exc
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{what} {path} is not UTF-8 text (invalid byte at offset {exc.start})",
            argument="path",
        ) from exc


def load_gains(path: str | Path) -> Gains:
    """Read gains from a JSON file written by ``eidmrc design`` (or ``{"Ko", "Km", "L"}``).

    Parameters
    ----------
    path : str or pathlib.Path
        JSON file holding either ``{"gains": {"Ko": ..., "Km": ..., "L": ...}}``
        or the three matrices at the top level.

    Returns
    -------
    Gains

    Raises
    ------
    ConfigError
        The file cannot be read, is not UTF-8 JSON (or is nested too deeply,
        or holds integers too long to parse), lacks ``Ko``, ``Km`` or ``L``, or
        holds matrices :class:`Gains` refuses.
    """
    path = Path(path)
    text = _read_text(path, "gains JSON")
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        reason = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise ConfigError(f"{path} is not valid JSON: {reason}", argument="gains") from exc
    data = data.get("gains", data) if isinstance(data, dict) else data
    if not isinstance(data, dict) or not {"Ko", "Km", "L"} <= set(data):
        raise ConfigError(f"{path} must hold Ko, Km and L", argument="gains")
    try:
        return Gains(Ko=data["Ko"], Km=data["Km"], L=data["L"])
    except InputError as exc:
        raise ConfigError(f"{path}: {exc}", argument="gains") from exc


# --- writing ---------------------------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write a {type(v).__name__} to TOML", argument="scenario")


def _channel_spec(sig: Signal) -> dict[str, Any]:
    if isinstance(sig, Sinusoid):
        return dict(
            kind="sinusoid",
            amplitude=sig.amplitude,
            omega=sig.omega,
            phase=sig.phase,
            offset=sig.offset,
        )
    if isinstance(sig, Ramp):
        return dict(kind="ramp", slope=sig.slope, start=sig.start, stop=sig.stop, offset=sig.offset)
    if isinstance(sig, Constant):
        return dict(kind="constant", value=sig.value)
    if isinstance(sig, Zero) and sig.dim == 1:
        return dict(kind="zero")
    raise ConfigError(
        f"cannot write a {type(sig).__name__} signal to TOML (only sinusoid, ramp, "
        "constant and zero channels)",
        argument="signals",
    )


def _signal_of(sig: Signal | None) -> Signal:
    # A Scenario replaces None by Zero; this only narrows the type.
    return Zero(1) if sig is None else sig


def _channels(sig: Signal) -> list[dict[str, Any]]:
    if isinstance(sig, Stack):
        return [spec for c in sig.channels for spec in _channels(c)]
    if isinstance(sig, Zero):
        return [dict(kind="zero")] * sig.dim
    return [_channel_spec(sig)]


def scenario_to_toml(scenario: Scenario, design: dict[str, Any] | None = None) -> str:
    """Write a scenario (and design keyword arguments) as TOML that :func:`load_config` reads.

    Parameters
    ----------
    scenario : Scenario
        The scenario to write: plant, MRC, EID filter, reference and
        disturbance signals, initial states, final time and tracking mode.
    design : dict, optional
        Design keyword arguments written as a ``[design]`` table; keys must be
        among ``DESIGN_KEYS``. ``None`` or an empty dict omits the table.

    Returns
    -------
    str
        TOML text with ``[plant]``, ``[mrc]``, ``[eid]``, ``[signals]``,
        ``[scenario]`` and (optionally) ``[design]`` tables, ending in a newline.

    Raises
    ------
    ConfigError
        The scenario holds something TOML cannot describe (a nonlinearity other
        than :class:`LinearStateCoupling`, a signal channel other than sinusoid,
        ramp, constant or zero, or a value of unsupported type), or ``design``
        has unknown keys.
    """
    plant = scenario.plant
    lines = ["[plant]"]
    for key in ("A", "B1", "C", "B2", "AS"):
        lines.append(f"{key} = {_toml_value(getattr(plant, key).tolist())}")
    lines.append(f"name = {_toml_value(plant.name)}")
    hf = plant.nonlinearity
    if isinstance(hf, LinearStateCoupling):
        spec = dict(
            kind="linear_state_coupling",
            gain=hf.gain,
            source=hf.source,
            direction=hf.direction.tolist(),
        )
        lines.append(f"nonlinearity = {_toml_value(spec)}")
    elif hf is not None:
        raise ConfigError(
            "only LinearStateCoupling nonlinearities can be written to TOML",
            argument="nonlinearity",
        )
    mrc = scenario.mrc
    cutoff = np.diag(mrc.wm).tolist() if mrc.is_diagonal else mrc.wm.tolist()
    lines += ["", "[mrc]", f"period = {_toml_value(mrc.period)}", f"cutoff = {_toml_value(cutoff)}"]
    eid = scenario.eid
    lines += ["", "[eid]"] + [
        f"{k} = {_toml_value(getattr(eid, k).tolist())}" for k in ("Ae", "Be", "Ce")
    ]
    lines += [
        "",
        "[signals]",
        f"reference = {_toml_value(_channels(_signal_of(scenario.reference)))}",
        f"disturbance = {_toml_value(_channels(_signal_of(scenario.disturbance)))}",
    ]
    lines += [
        "",
        "[scenario]",
        f"x0 = {_toml_value(np.asarray(scenario.x0).tolist())}",
        f"xo0 = {_toml_value(np.asarray(scenario.xo0).tolist())}",
        f"t_final = {_toml_value(scenario.t_final)}",
        f"tracking = {_toml_value(scenario.tracking)}",
        f"name = {_toml_value(scenario.name)}",
    ]
    if design:
        _check_keys("design", design, DESIGN_KEYS)
        lines += ["", "[design]"] + [f"{k} = {_toml_value(v)}" for k, v in design.items()]
    return "\n".join(lines) + "\n"

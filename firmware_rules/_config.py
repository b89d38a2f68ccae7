"""The agent's config file: initial parameter values, as TOML or JSON.

A flat table of parameter names (see :mod:`firmware_rules._params`), for example::

    SWARM_K = 3
    SWARM_N = 6
    SWARM_RESERVE = 0.25

The OCU may change any of them later with PARAM_SET; ``--id`` on the command line wins over
SWARM_ID here.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from firmware_rules._errors import AgentConfigError
from firmware_rules._params import BY_NAME, check_value


def load_config(path: str | Path) -> dict[str, float]:
    """Parameter values from a TOML (any suffix but .json) or JSON file, validated."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise AgentConfigError(f"cannot read config file {p}: {exc.strerror}") from None
    try:
        data = json.loads(raw) if p.suffix.lower() == ".json" else tomllib.loads(raw.decode())
    except (ValueError, UnicodeDecodeError) as exc:
        raise AgentConfigError(f"config file {p} is not valid: {exc}") from None
    if not isinstance(data, dict):
        raise AgentConfigError(f"config file {p} must hold a table of parameter names")
    out: dict[str, float] = {}
    for name, value in data.items():
        spec = BY_NAME.get(str(name))
        if spec is None:
            raise AgentConfigError(
                f"config file {p}: unknown parameter {name!r} (known: {', '.join(BY_NAME)})"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise AgentConfigError(f"config file {p}: {name} must be a number, got {value!r}")
        problem = check_value(spec, float(value))
        if problem:
            raise AgentConfigError(f"config file {p}: {problem}")
        out[spec.name] = float(value)
    return out

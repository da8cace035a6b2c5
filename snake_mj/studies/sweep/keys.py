"""Dotted scenario keys of sweep files (``robot.n_links``, ``formation.robots[2].x0``,
``formation.robots[*].x0``, ``faults[0].sigma``): which declared field a key names, and reading
and setting one in a scenario's plain data. Used by :mod:`.spec` for axes, ``[set]`` and
variants; knows nothing of points or designs."""

from __future__ import annotations

import math
import re
from typing import Any

from snake_mj.core import config as cfg
from snake_mj.core import params
from snake_mj.core.params import ConfigError

ROBOT_KEY = re.compile(r"formation\.robots\[(\d+|\*)\]\.(\w+)$")
"""One robot's field (1-based id) or every robot's (``*``)."""
FAULT_KEY = re.compile(r"faults\[(\d+)\]\.(\w+)$")
"""A field of the scenario's ``[[faults]]`` entry at a 0-based place."""


def check_key(key: str, where: str) -> params.FieldSpec:
    """The declared field that dotted ``key`` names, or a ConfigError."""
    if key == "name":
        return params.FieldSpec("name", str, "scenario", None, None, None)
    if "[]" in key:
        raise ConfigError(f"{where}: {key!r} is not a scenario key (one robot's field is "
                          "formation.robots[2].x0 with its 1-based id, every robot's "
                          "formation.robots[*].x0)")
    generic = FAULT_KEY.sub(r"faults[].\2", ROBOT_KEY.sub(r"formation.robots[].\2", key))
    for spec in cfg.field_specs():
        if spec.path == generic:
            return spec
    raise ConfigError(f"{where}: {key!r} is not a scenario key (e.g. robot.n_links, "
                      "formation.v_d, formation.robots[1].theta0_deg, faults[0].sigma)")


def robot_indices(selector: str, n: int, where: str) -> list[int]:
    if selector == "*":
        return list(range(n))
    rid = int(selector)
    if not 1 <= rid <= n:
        raise ConfigError(f"{where}: robot id {rid}; allowed range is [1, {n}] (1-based ids)")
    return [rid - 1]


def get(data: dict, key: str) -> Any:
    m = ROBOT_KEY.match(key)
    if m:
        return data["formation"]["robots"][0 if m[1] == "*" else int(m[1]) - 1][m[2]]
    f = FAULT_KEY.match(key)
    if f:
        return data["faults"][int(f[1])][f[2]]
    node = data
    for part in key.split("."):
        node = node[part]
    return node


def assign(data: dict, key: str, value: Any, n_robots: int, where: str) -> None:
    m = ROBOT_KEY.match(key)
    if m:
        for i in robot_indices(m[1], n_robots, where):
            data["formation"]["robots"][i][m[2]] = value
        return
    f = FAULT_KEY.match(key)
    if f:
        faults = data.get("faults") or []
        if int(f[1]) >= len(faults):
            raise ConfigError(f"{where}: {key}: the scenario has {len(faults)} [[faults]] "
                              f"(0-based places 0..{len(faults) - 1})")
        faults[int(f[1])][f[2]] = value
        return
    node = data
    parts = key.split(".")
    for part in parts[:-1]:
        node = node[part]
    node[parts[-1]] = value


def round_int(v: Any) -> Any:
    """An integer field's value: a finite float rounded (anything else left to the check)."""
    return int(round(v)) if isinstance(v, float) and math.isfinite(v) else v


def flatten_table(table: dict[str, Any], prefix: str = ""):
    """``{"robot": {"n_links": 8}}`` and ``{"robot.n_links": 8}`` alike -> dotted pairs."""
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            yield from flatten_table(v, key)
        else:
            yield key, v

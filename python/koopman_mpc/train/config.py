"""Training configuration: presets, TOML loading and validation (standard library only).

A config file is TOML::

    preset = "default"          # paper | default | fast: the values everything else overrides
    seed = 0
    [model]
    structure = "bilinear"
    [optim]
    lr = 1e-3

Unknown keys and out-of-range values are errors that name the key and the allowed values, raised
before any data is read or any training starts.
"""

from __future__ import annotations

import copy
import json
import sys
from typing import Any, Dict, List, Mapping, Optional, Tuple

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python < 3.11 only
    import tomli as tomllib


class ConfigError(ValueError):
    """A bad training configuration (the message names the key)."""


# Every key, its type, and its allowed values: ("float", lo, hi, lo_open), ("int", lo, hi),
# ("choice", [...]), ("bool",), ("int_list", lo, hi).
SCHEMA: Dict[str, Dict[str, Tuple[Any, ...]]] = {
    "": {
        "preset": ("choice", ["paper", "default", "fast"]),
        "seed": ("int", 0, 2**63 - 1),
        "device": ("choice", ["auto", "cpu", "cuda"]),
        "threads": ("int", 1, 256),
        "dtype": ("choice", ["float32", "float64"]),
    },
    "model": {
        "lifted_dim": ("int", 4, 1024),
        "encoder_input": ("choice", ["full-state", "heading"]),
        "encoder_hidden": ("int_list", 1, 4096),
        "decoder": ("choice", ["mlp", "state"]),
        "decoder_hidden": ("int_list", 1, 4096),
        "activation": ("choice", ["relu", "tanh", "silu", "softplus"]),
        "structure": ("choice", ["linear", "bilinear"]),
        "input_map": ("choice", ["identity", "speed-yaw-rate"]),
        "wheelbase": ("float", 0.0, 10.0, True),
        "symmetric": ("bool",),
        "a_constraint": ("choice", ["none", "penalty"]),
        "spectral_max": ("float", 0.0, 2.0, True),
        "spectral_weight": ("float", 0.0, 1e9, False),
    },
    "loss": {
        "horizon": ("int", 1, 100000),
        "alpha": ("float", 0.0, 1e9, False),
        "beta": ("float", 0.0, 1e9, False),
        "gamma": ("float", 0.0, 1e9, False),
        "mu": ("float", 0.0, 1e9, False),
        "normalize_states": ("bool",),
        "linear_loss": ("choice", ["absolute", "relative"]),
        "windows": ("choice", ["all", "one"]),
        "l2": ("choice", ["sum", "mean"]),
    },
    "optim": {
        "lr": ("float", 0.0, 1.0, True),
        "batch_size": ("int", 1, 1_000_000),
        "max_epochs": ("int", 1, 1_000_000),
        "patience": ("int", 0, 1_000_000),
        "min_delta": ("float", 0.0, 1.0, False),
        "monitor": ("choice", ["val_loss", "val_rmse_heading"]),
        "lr_decay_factor": ("float", 0.0, 1.0, True),
        "lr_decay_patience": ("int", 0, 1_000_000),
        "min_lr": ("float", 0.0, 1.0, False),
        "grad_clip": ("float", 0.0, 1e9, False),
        "max_time_min": ("float", 0.0, 1e7, False),
        "max_train_trajectories": ("int", 0, 100_000_000),
    },
    "validation": {
        "rollout_trajectories": ("int", 0, 100_000_000),
        "rollout_steps": ("int", 0, 1_000_000),
    },
}

_PAPER: Dict[str, Dict[str, Any]] = {
    "": {"preset": "paper", "seed": 0, "device": "auto", "threads": 2, "dtype": "float32"},
    "model": {
        "lifted_dim": 13,
        "encoder_input": "full-state",
        "encoder_hidden": [64, 128, 64],
        "decoder": "mlp",
        "decoder_hidden": [128, 64, 64],
        "activation": "relu",
        "structure": "linear",
        "input_map": "identity",
        "wheelbase": 0.5,
        "symmetric": False,
        "a_constraint": "none",
        "spectral_max": 1.0,
        "spectral_weight": 10.0,
    },
    "loss": {
        "horizon": 43,
        "alpha": 1.0,
        "beta": 1.0,
        "gamma": 1.0,
        "mu": 1.0,
        "normalize_states": False,
        "linear_loss": "absolute",
        "windows": "all",
        "l2": "sum",
    },
    "optim": {
        "lr": 1e-4,
        "batch_size": 128,
        "max_epochs": 500,
        "patience": 20,
        "min_delta": 0.0,
        "monitor": "val_loss",
        "lr_decay_factor": 1.0,
        "lr_decay_patience": 10,
        "min_lr": 0.0,
        "grad_clip": 0.0,
        "max_time_min": 0.0,
        "max_train_trajectories": 0,
    },
    "validation": {"rollout_trajectories": 1000, "rollout_steps": 0},
}


def _derive(base: Dict[str, Dict[str, Any]], changes: Dict[str, Dict[str, Any]]) -> Dict[str, Dict[str, Any]]:
    out = copy.deepcopy(base)
    for section, values in changes.items():
        out[section].update(values)
    return out


PRESETS: Dict[str, Dict[str, Dict[str, Any]]] = {
    # Table 2 of the paper, its full-state encoder, MLP decoder and input-linear model.
    "paper": _PAPER,
    # docs/design.md#symmetry: the encoder reads (sin θ, cos θ) only, X, Y, θ enter as the identity
    # part of z, A's spectral radius is kept ≤ 1, lr 1e-3 (the paper's 1e-4 needs about an hour).
    "default": _derive(
        _PAPER,
        {
            "": {"preset": "default"},
            "model": {
                "encoder_input": "heading",
                "decoder": "state",
                "symmetric": True,
                "a_constraint": "penalty",
                "spectral_weight": 1000.0,
                "activation": "tanh",
            },
            "loss": {"mu": 1e-6, "normalize_states": True, "linear_loss": "relative"},
            "optim": {
                "lr": 1e-3,
                "max_epochs": 200,
                "patience": 15,
                "monitor": "val_rmse_heading",
                "lr_decay_factor": 0.5,
                "lr_decay_patience": 4,
                "min_lr": 1e-5,
                "grad_clip": 10.0,
            },
        },
    ),
    # Small and quick, for tests: a few epochs of a small network.
    "fast": _derive(
        _PAPER,
        {
            "": {"preset": "fast"},
            "model": {
                "lifted_dim": 7,
                "encoder_input": "heading",
                "encoder_hidden": [16, 16],
                "decoder": "state",
                "decoder_hidden": [16, 16],
                "activation": "tanh",
                "symmetric": True,
                "a_constraint": "penalty",
            },
            "loss": {"horizon": 10, "mu": 1e-6, "normalize_states": True, "linear_loss": "relative"},
            "optim": {"lr": 3e-3, "batch_size": 32, "max_epochs": 5, "patience": 5, "monitor": "val_loss"},
            "validation": {"rollout_trajectories": 64, "rollout_steps": 0},
        },
    ),
}

# Keys that may change when a run is resumed (everything else must match the checkpoint).
RESUMABLE = {
    ("", "device"),
    ("", "threads"),
    ("optim", "max_epochs"),
    ("optim", "patience"),
    ("optim", "max_time_min"),
}


def _key(section: str, key: str) -> str:
    return f"{section}.{key}" if section else key


def set_checked(cfg: Dict[str, Dict[str, Any]], section: str, key: str, value: Any) -> None:
    """Sets ``cfg[section][key]`` to ``value`` after the same check as a config file's value
    (:class:`ConfigError` naming the key when it is not allowed)."""
    cfg[section][key] = _check(section, key, value, SCHEMA[section][key])


def resumable_keys() -> List[str]:
    """The names (``section.key``) of the :data:`RESUMABLE` keys, in their sorted order."""
    return [_key(s, k) for s, k in sorted(RESUMABLE)]


def _check(section: str, key: str, value: Any, spec: Tuple[Any, ...]) -> Any:
    name = _key(section, key)
    kind = spec[0]
    if kind == "choice":
        if not isinstance(value, str) or value not in spec[1]:
            raise ConfigError(f"config: `{name}` = {value!r} is not allowed (allowed: {', '.join(spec[1])})")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"config: `{name}` = {value!r} must be true or false")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config: `{name}` = {value!r} must be an integer in [{spec[1]}, {spec[2]}]")
        if not spec[1] <= value <= spec[2]:
            raise ConfigError(f"config: `{name}` = {value} is out of range (allowed: [{spec[1]}, {spec[2]}])")
        return value
    if kind == "float":
        lo, hi, lo_open = spec[1], spec[2], spec[3]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config: `{name}` = {value!r} must be a number")
        v = float(value)
        ok = (v > lo if lo_open else v >= lo) and v <= hi
        if not ok or v != v:
            interval = f"({lo}, {hi}]" if lo_open else f"[{lo}, {hi}]"
            raise ConfigError(f"config: `{name}` = {value} is out of range (allowed: {interval})")
        return v
    if kind == "int_list":
        if not isinstance(value, list) or not value or not all(
            isinstance(v, int) and not isinstance(v, bool) and spec[1] <= v <= spec[2] for v in value
        ):
            raise ConfigError(
                f"config: `{name}` = {value!r} must be a non-empty list of integers in [{spec[1]}, {spec[2]}]"
            )
        return list(value)
    raise AssertionError(kind)


def resolve(user: Mapping[str, Any], preset: Optional[str] = None) -> Dict[str, Dict[str, Any]]:
    """Validates a user config (the parsed TOML) and merges it over its preset.

    ``preset`` overrides the file's ``preset`` key (the CLI's ``--preset``).
    """
    user = dict(user)
    chosen = preset if preset is not None else user.get("preset", "default")
    _check("", "preset", chosen, SCHEMA[""]["preset"])
    out = copy.deepcopy(PRESETS[chosen])
    for key, value in user.items():
        if isinstance(value, dict):
            if key not in SCHEMA or key == "":
                raise ConfigError(
                    f"config: unknown section `[{key}]` (allowed: {', '.join(s for s in SCHEMA if s)})"
                )
            for sub, v in value.items():
                if sub not in SCHEMA[key]:
                    raise ConfigError(
                        f"config: unknown key `{key}.{sub}` (allowed in [{key}]: {', '.join(SCHEMA[key])})"
                    )
                out[key][sub] = _check(key, sub, v, SCHEMA[key][sub])
        else:
            if key not in SCHEMA[""]:
                sections = ", ".join(f"[{s}]" for s in SCHEMA if s)
                raise ConfigError(
                    f"config: unknown key `{key}` (allowed at the top: {', '.join(SCHEMA[''])}; sections {sections})"
                )
            out[""][key] = _check("", key, value, SCHEMA[""][key])
    out[""]["preset"] = chosen
    _cross_checks(out)
    return out


def _cross_checks(cfg: Dict[str, Dict[str, Any]]) -> None:
    m = cfg["model"]
    if m["lifted_dim"] <= 3:
        raise ConfigError("config: `model.lifted_dim` must exceed the state dimension 3")
    if m["symmetric"] and m["encoder_input"] == "full-state":
        raise ConfigError(
            "config: `model.symmetric = true` needs `model.encoder_input = \"heading\"` "
            "(with the full-state encoder the features depend on X, Y)"
        )


def load(path: str, preset: Optional[str] = None) -> Dict[str, Dict[str, Any]]:
    """Reads and resolves a TOML config file."""
    try:
        with open(path, "rb") as f:
            user = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"config: file `{path}` not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config: `{path}` is not valid TOML: {e}") from None
    try:
        return resolve(user, preset)
    except ConfigError as e:
        raise ConfigError(f"{e} (in `{path}`)") from None


def to_toml(cfg: Mapping[str, Mapping[str, Any]]) -> str:
    """The resolved config as TOML text (what the run used)."""
    lines: List[str] = []

    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, float):
            return repr(v)
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return str(v)

    for k, v in cfg[""].items():
        lines.append(f"{k} = {fmt(v)}")
    for section in SCHEMA:
        if not section:
            continue
        lines.append("")
        lines.append(f"[{section}]")
        for k, v in cfg[section].items():
            lines.append(f"{k} = {fmt(v)}")
    return "\n".join(lines) + "\n"


def differences(a: Mapping[str, Mapping[str, Any]], b: Mapping[str, Mapping[str, Any]]) -> List[str]:
    """Keys whose values differ between two resolved configs, ignoring :data:`RESUMABLE`."""
    out = []
    for section in SCHEMA:
        for key in SCHEMA[section]:
            if (section, key) in RESUMABLE:
                continue
            if a.get(section, {}).get(key) != b.get(section, {}).get(key):
                out.append(_key(section, key))
    return out


def upgrade(old: Mapping[str, Mapping[str, Any]]) -> Dict[str, Dict[str, Any]]:
    """A resolved config from an older checkpoint with the keys added since filled in from its
    preset (their defaults then were the preset's)."""
    preset = old.get("", {}).get("preset", "default")
    out = copy.deepcopy(PRESETS.get(preset, PRESETS["default"]))
    for section, values in old.items():
        out.setdefault(section, {}).update(values)
    return out

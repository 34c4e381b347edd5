#!/usr/bin/env python3
"""Prints a JSON object (or the member at a dotted path) as a TOML table.

    json_to_toml.py FILE.json PATH.IN.JSON TABLE.NAME

`null` members are left out (serde's `Option` defaults). Used by scripts/run-all.sh to give the
daemon exactly the controller configuration that `kmpc run --json` reports.
"""
import json
import math
import sys


def scalar(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(scalar(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} inline")


def emit(table, name, out):
    plain = {k: v for k, v in table.items() if v is not None and not isinstance(v, dict)}
    nested = {k: v for k, v in table.items() if isinstance(v, dict)}
    out.append(f"[{name}]")
    for k, v in plain.items():
        out.append(f"{k} = {scalar(v)}")
    out.append("")
    for k, v in nested.items():
        emit(v, f"{name}.{k}", out)


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    with open(sys.argv[1]) as f:
        value = json.load(f)
    for key in sys.argv[2].split("."):
        value = value[key]
    out = []
    emit(value, sys.argv[3], out)
    print("\n".join(out))


if __name__ == "__main__":
    main()

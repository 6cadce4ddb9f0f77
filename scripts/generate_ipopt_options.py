"""Regenerate ``moderl_ocp/ocp/ipopt_options.json``: IPOPT's documented options and types.

IPOPT prints the documentation of every registered option (name, type, valid range or
values) when asked with ``print_options_documentation``; this script runs that once on a
one-variable NLP through CasADi, parses IPOPT's Doxygen-style output and writes the table
that :mod:`moderl_ocp.ocp.options` validates ``SolverSettings.ipopt_options`` against.

Run it after a casadi (i.e. IPOPT) upgrade::

    python scripts/generate_ipopt_options.py
"""

from __future__ import annotations

import html
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "moderl_ocp" / "ocp" / "ipopt_options.json"

_CHILD = """
import casadi as ca
x = ca.MX.sym("x")
opts = {"print_options_documentation": "yes", "print_advanced_options": "yes",
        "print_options_mode": "doxygen"}
ca.nlpsol("s", "ipopt", {"x": x, "f": x**2}, {"ipopt": opts, "print_time": False})(x0=1)
"""

_OPTION = re.compile(r"<strong>(\w+)</strong>(.*?)</blockquote>", re.S)
_RANGE = re.compile(r"The valid range for this (real|integer) option is (.*?) and its default")
_STRING = re.compile(r"The default value for this string option is")
_VALUES = re.compile(r"Possible values:(.*)", re.S)


def _bound(text: str) -> float:
    return float(text.replace("+inf", "inf"))


def _parse_range(text: str) -> dict:
    """``0 < tol``, ``0 &le; x &le; 1``, ``unrestricted`` → low/high and openness."""
    text = html.unescape(text).replace("≤", "<=")
    out: dict = {"low": None, "low_open": False, "high": None, "high_open": False}
    if text.strip() == "unrestricted":
        return out
    parts = re.split(r"\s*(<=|<)\s*", text.strip())
    # parts: [low, op, name] or [name, op, high] or [low, op, name, op, high]
    if len(parts) == 5:
        out.update(low=_bound(parts[0]), low_open=parts[1] == "<")
        out.update(high=_bound(parts[4]), high_open=parts[3] == "<")
    elif len(parts) == 3:
        try:
            out.update(low=_bound(parts[0]), low_open=parts[1] == "<")
        except ValueError:
            out.update(high=_bound(parts[2]), high_open=parts[1] == "<")
    else:
        raise ValueError(f"cannot parse IPOPT range {text!r}")
    return out


def parse(doc: str) -> dict[str, dict]:
    """The option table from IPOPT's Doxygen documentation text."""
    table: dict[str, dict] = {}
    for name, body in _OPTION.findall(doc):
        m = _RANGE.search(body)
        if m:
            table[name] = {"type": m.group(1), **_parse_range(m.group(2))}
            continue
        if _STRING.search(body):
            values = None
            v = _VALUES.search(body)
            if v:
                block = v.group(1).strip()
                if block.startswith("-"):
                    values = [ln.strip()[2:].split(":")[0].strip() for ln in block.splitlines()]
                    values = [x for x in values if x]
                else:
                    values = [x.strip() for x in block.split(",") if x.strip()]
                if "*" in values:  # any string (file names)
                    values = None
            table[name] = {"type": "string", "values": values}
    return table


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run(
            [sys.executable, "-c", _CHILD], capture_output=True, text=True, cwd=tmp,
            env={**os.environ, "PYTHONWARNINGS": "ignore"}, check=True,
        )  # fmt: skip
    table = parse(proc.stdout)
    if len(table) < 100 or "tol" not in table or "mu_strategy" not in table:
        raise SystemExit(f"parsed only {len(table)} options; IPOPT's output format changed?")
    import casadi

    data = {
        "generated_by": "scripts/generate_ipopt_options.py",
        "casadi_version": casadi.__version__,
        "options": dict(sorted(table.items())),
    }
    OUT.write_text(json.dumps(data, indent=1) + "\n")
    sys.stdout.write(f"wrote {len(table)} IPOPT options to {OUT}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

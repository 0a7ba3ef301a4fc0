"""``whsim validate``, ``whsim schema`` and ``whsim policies``: look before you run."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer

from whsim.cli.common import (
    EXIT_BAD_INPUT,
    OPTS,
    err,
    out,
)
from whsim.errors import WhsimError


def validate(
    files: Annotated[list[str], typer.Argument(help="Scenario YAML paths or shipped names.")],
) -> None:
    """Check scenario files; print each problem as file:line: field: message."""
    from whsim.scenario import load_scenario
    from whsim.traffic import traffic_warnings

    problems: list[str] = []
    warnings: list[str] = []
    for f in files:
        try:
            scn = load_scenario(f)
            scn.build_layout()
        except WhsimError as exc:
            problems.extend(str(exc).splitlines())
        else:
            found = [f"{f}: warning: {w}" for w in traffic_warnings(scn)]
            warnings += found
            if not OPTS.quiet and not OPTS.json:
                out.print(f"{f}: ok ({scn.name})" + (" with warnings" if found else ""))
    for w in warnings:
        err.print(w, markup=False, highlight=False)
    if OPTS.json:
        out.print_json(data={"ok": not problems, "problems": problems, "warnings": warnings})
    for p in problems:
        err.print(p, markup=False, highlight=False)
    if problems:
        raise typer.Exit(EXIT_BAD_INPUT)


def schema() -> None:
    """Print the JSON Schema of scenario YAML (for editor completion)."""
    from whsim.scenario import scenario_json_schema

    sys.stdout.write(json.dumps(scenario_json_schema(), indent=2) + "\n")


def list_policies() -> None:
    """List the dispatchers and navigators, with one-line docs."""
    from policies.base import available_dispatchers, available_navigators

    d, n = available_dispatchers(), available_navigators()
    if OPTS.json:
        out.print_json(data={"dispatchers": d, "navigators": n})
        return
    for title, table in (("Dispatchers", d), ("Navigators", n)):
        out.print(f"{title}:", markup=False)
        width = max(map(len, table)) if table else 0
        for name, doc in table.items():
            out.print(f"  {name:<{width}}  {doc}", markup=False, highlight=False)

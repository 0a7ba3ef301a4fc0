"""``whsim fit-demand``: the rate and class section of a scenario, fitted to an order file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from whsim.cli.common import OPTS, command_line, out
from whsim.errors import WhsimError


def fit_demand(
    file: Annotated[Path, typer.Argument(help="An order file (CSV, or Parquet with pyarrow).")],
    hours: Annotated[
        float | None,
        typer.Option(
            "--hours",
            help="Hours a day the orders are spread over (default: from the hour of the "
            "earliest order to the hour after the latest).",
        ),
    ] = None,
    classes: Annotated[
        int,
        typer.Option(
            "--classes", help="Classes to cluster the cells into without a 'class' column.", min=1
        ),
    ] = 3,
    out_file: Annotated[
        Path | None, typer.Option("--out", help="Write the section to this file, not stdout.")
    ] = None,
) -> None:
    """Fit orders_per_hour and demand classes to an order file; print the YAML section.

    The section replaces a scenario's `demand:` (without `source`), so the site's
    demand can be drawn for days the file does not hold. The rate comes with its
    exact 95% Poisson interval and each class's share with its Wilson interval.
    """
    from whsim.atomic import atomic_write_text
    from whsim.demand_fit import fit_demand as fit
    from whsim.orders import read_order_rows

    if hours is not None and not hours > 0:
        raise WhsimError(f"--hours: must be > 0, got {hours:g}")
    result = fit(read_order_rows(file), hours=hours, classes=classes)
    text = result.to_yaml(command=" ".join(command_line()))
    if out_file is not None:
        if out_file.is_dir():
            raise WhsimError(f"--out {out_file}: is a folder; give a file name")
        atomic_write_text(out_file, text)
        if not OPTS.quiet:
            out.print(f"Wrote {out_file}", markup=False, highlight=False)
        return
    if OPTS.json:
        out.print_json(
            data={
                "source": result.source,
                "days": result.days,
                "orders": result.orders,
                "hours": result.hours,
                "orders_per_hour": result.rate,
                "orders_per_hour_ci": list(result.rate_ci),
                "reshuffle": result.reshuffle,
                "classes": [
                    {
                        "name": c.name,
                        "cells": c.cells,
                        "orders": c.share,
                        "orders_ci": list(c.share_ci),
                        "count": c.orders,
                    }
                    for c in result.classes
                ],
            }
        )
        return
    # print, not the rich console: the YAML must come out exactly, unwrapped.
    print(text, end="")

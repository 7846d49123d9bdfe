"""``amtc campaign``: a Monte-Carlo campaign on a Dask cluster (see :mod:`amtc.flight.campaign`).

Exit status: 0 every run flew (completed or not: completion is a result, in the rows);
1 some runs failed with an error (their rows say why); 2 a bad campaign file, scenario or
option (one line on standard error, nothing written).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer

from amtc.errors import AmtcError


def register(app: typer.Typer) -> None:
    """Add the ``campaign`` command to ``app``."""
    app.command(name="campaign")(campaign)


def campaign(
    scenario: str | None = typer.Argument(None, help="Built-in scenario name or scenario YAML file (or give --file)."),
    file: Path | None = typer.Option(None, "--file", "-f", help="Campaign YAML file (scenario, controllers, seeds, seed, parameters, keep_worst)."),
    controllers: str | None = typer.Option(None, "--controllers", help="Comma-separated controllers, e.g. amtc,amtc:no-adapt,gain-scheduled (overrides the file)."),
    seeds: int | None = typer.Option(None, "--seeds", help="Samples per grid case (overrides the file; default 10)."),
    seed: int | None = typer.Option(None, "--seed", help="Campaign seed every run's seeds derive from (overrides the file; default 1)."),
    vary: list[str] | None = typer.Option(None, "--vary", help="NAME=SPEC, repeatable: X, uniform:LO:HI, normal:MEAN:STD:MIN:MAX, choice:A,B or grid:A,B (with a scenario, not --file)."),
    keep_worst: int | None = typer.Option(None, "--keep-worst", help="Full logs of each controller's N worst runs (default 2)."),
    workers: int | None = typer.Option(None, "--workers", min=1, max=512, help="Worker processes of the local Dask cluster (default: all cores)."),
    address: str | None = typer.Option(None, "--address", help="Join an existing Dask scheduler (tcp://HOST:8786) instead of starting a local cluster."),
    out: Path = typer.Option(Path("out/campaign"), "--out", help="Output directory."),
    design: Path | None = typer.Option(None, "--design", help="Design file from `amtc design`."),
    report: bool = typer.Option(False, "--report", help="Also write the HTML report of each kept worst run (a few seconds each)."),
    as_json: bool = typer.Option(False, "--json", help="Print campaign.json's content as one JSON object instead of the table."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Fly a Monte-Carlo campaign: controllers × seeds × parameter grid on a Dask cluster.

    Writes runs.parquet and runs.csv (one row per run), stats.json (per controller: mean,
    std, p95, worst), paired.json (ratios and Wilcoxon tests per pair of controllers),
    plots/campaign.png (box and violin per figure), worst/ (full logs of the worst runs) and campaign.json.
    """
    t0 = time.perf_counter()
    from amtc.cli import _fail, _print_json
    from amtc.cli import progress as prog
    from amtc.flight import campaign as cmod

    try:
        if (scenario is None) == (file is None):
            raise cmod.CampaignError("options", "SCENARIO", "", "give a scenario or --file CAMPAIGN.yaml, not both")
        if file is not None:
            if vary:
                raise cmod.CampaignError("options", "--vary", vary[0], "put the parameters in the campaign file")
            loaded = cmod.load_campaign(file)
            over: dict[str, Any] = {}
            if controllers is not None:
                over["controllers"] = [c.strip() for c in controllers.split(",") if c.strip()]
            for key, val in (("seeds", seeds), ("seed", seed), ("keep_worst", keep_worst)):
                if val is not None:
                    over[key] = val
            if over:
                data = {**loaded.campaign.model_dump(mode="json", exclude_none=True), **over}
                camp = cmod.campaign_from_dict(data, source_name=f"{file} with options")
                loaded = cmod.LoadedCampaign(camp, loaded.scenario, str(file))
                cmod.plan_runs(loaded)
        else:
            assert scenario is not None
            names = [c.strip() for c in (controllers or "amtc,gain-scheduled").split(",") if c.strip()]
            loaded = cmod.campaign_from_options(
                scenario, controllers=names, seeds=10 if seeds is None else seeds, seed=1 if seed is None else seed,
                keep_worst=2 if keep_worst is None else keep_worst, vary=vary or (),
            )
        n_runs = len(cmod.plan_runs(loaded))
        with prog.bar(f"campaign {loaded.scenario.name}", None, quiet=quiet) as bar:
            def cb(done: int, total: int) -> None:
                bar.update(done, total=total)

            result = cmod.run_campaign(loaded, out_dir=out, workers=workers, address=address, design_path=design,
                                       progress=cb, report=report)
    except AmtcError as exc:
        _fail(exc, 2)
    wall = time.perf_counter() - t0
    if as_json:
        _print_json({k: v for k, v in result.items() if k not in ("rows", "stats", "paired")} | {"stats": result["stats"]})
    else:
        _print_table(result)
        typer.echo(
            f"campaign {result['scenario']}: {n_runs} runs on {result['workers']} workers, "
            f"{result['errors']} with errors; {result['runs_per_s']:.2f} runs/s; {wall:.1f} s wall"
        )
        typer.echo(f"written: {out / 'runs.parquet'}, {out / 'runs.csv'}, {out / 'stats.json'}, "
                   f"{out / 'paired.json'}, {out / 'plots'}/, {out / 'worst'}/")
    if result["errors"]:
        raise typer.Exit(1)


def _print_table(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    from amtc.flight.campaign import FIGURES

    stats = result["stats"]
    t = Table(title=f"{result['scenario']}: {result['runs']} runs")
    for col in ("figure", "controller", "n", "mean", "std", "p95", "worst"):
        text = col in ("figure", "controller")
        t.add_column(col, justify="left" if text else "right", no_wrap=text)
    for name in FIGURES:
        for i, c in enumerate(stats):
            s = stats[c].get(name)
            if not s or s["n"] == 0:
                t.add_row(name if i == 0 else "", c, "0", "-", "-", "-", "-", end_section=i == len(stats) - 1)
                continue
            t.add_row(name if i == 0 else "", c, str(s["n"]),
                      *(f"{s[k]:.4g}" for k in ("mean", "std", "p95", "worst")), end_section=i == len(stats) - 1)
    Console().print(t)
    for p in result["paired"]:
        f = p["figures"].get("position_error_rms_ft", {})
        r, w = f.get("ratio_b_over_a"), f.get("wilcoxon")
        if r is None:
            continue
        pv = "-" if w is None else f"{w['p_b_better']:.3g}"
        typer.echo(f"{p['b']} / {p['a']} position error rms: median ratio {r['median']:.3f} "
                   f"[p5 {r['p5']:.3f}, p95 {r['p95']:.3f}], {p['b']} lower in {100 * f['fraction_b_better']:.0f}% "
                   f"of {f['n']} pairs, Wilcoxon p({p['b']} better) = {pv}")

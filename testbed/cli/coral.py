"""``testbed coral-eval``: CorAl and baseline accuracy against translation error."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.table import Table

from testbed.cli.common import safe_name
from testbed.terminal import console, friendly_errors, progress_bar

SourcesOpt = Annotated[
    list[str],
    typer.Option(
        help="CARMEN logs (.log / .log.gz), ROS 2 bags with ground truth (testbed record) "
        "or world specs to simulate along their route; "
        "repeat the option or separate with commas."
    ),
]


def _split(values: list[str]) -> list[str]:
    return [v.strip() for item in values for v in item.split(",") if v.strip()]


def _source_name(spec: str) -> str:
    name = Path(spec).name.removesuffix(".gz").removesuffix(".log").removesuffix("-corrected")
    return safe_name(name)


def register(app: typer.Typer) -> None:
    """Add ``coral-eval`` to the ``testbed`` app."""

    @app.command("coral-eval")
    @friendly_errors
    def coral_eval(
        train: SourcesOpt,
        test: SourcesOpt,
        out: Annotated[
            Path | None,
            typer.Option(help="Results folder (default results/coral/<train>-to-<test>)."),
        ] = None,
        radius: Annotated[
            float | None,
            typer.Option(help="CorAl's small radius (m); default 0.3 (the wide one is 0.5)."),
        ] = None,
        gate: Annotated[
            float | None,
            typer.Option(
                help="Gate of the point-to-point / point-to-line baselines (m); default 0.3."
            ),
        ] = None,
        max_pairs: Annotated[int, typer.Option(help="Most pairs per source and pair kind.")] = 300,
        refine: Annotated[
            bool,
            typer.Option(help="Refine each pair's aligned pose by ICP before labelling."),
        ] = True,
        seed: Annotated[int, typer.Option(help="Seed of pair sampling and perturbations.")] = 0,
    ) -> None:
        """Train CorAl and the baselines on TRAIN, plot accuracy vs translation error on TEST."""
        import dataclasses

        from testbed.studies.coral import EvalConfig, run_coral_eval

        train_specs, test_specs = _split(train), _split(test)
        config = EvalConfig(max_pairs=max_pairs, seed=seed)
        if not refine:
            config = dataclasses.replace(config, refine_gate_m=None)
        if radius is not None:
            config = dataclasses.replace(
                config, coral=dataclasses.replace(config.coral, radius_m=radius)
            )
        if gate is not None:
            config = dataclasses.replace(
                config,
                p2p=dataclasses.replace(config.p2p, max_distance_m=gate),
                p2l=dataclasses.replace(config.p2l, max_distance_m=gate),
            )
        if out is None:
            tr = "+".join(_source_name(s) for s in train_specs)
            te = "+".join(_source_name(s) for s in test_specs)
            out = Path("results/coral") / f"{tr}-to-{te}"
        label = "[bold]coral-eval[/] {task.description}"
        with progress_bar(label, count=True, elapsed=True) as bar:
            task = bar.add_task("loading", total=None)

            def progress(stage: str, done: int, total: int) -> None:
                bar.update(task, description=stage, completed=done, total=total)

            result = run_coral_eval(train_specs, test_specs, config, out, progress)
        first = result.rows[0]
        n_pairs = ", ".join(
            f"{k} {next(r.n for r in result.rows if r.pair_kind == k)}"
            for k in dict.fromkeys(r.pair_kind for r in result.rows)
        )
        table = Table(
            title=f"balanced accuracy (%) vs translation error (m)\n"
            f"train {first.train} -> test {first.test}; pairs: {n_pairs}",
            box=box.SIMPLE_HEAD,
            padding=(0, 1, 0, 0),
        )
        for col in ("pairs", "method", *(f"{e:g}" for e in config.errors_m)):
            left = col in ("pairs", "method")
            table.add_column(col, justify="left" if left else "right", no_wrap=True, min_width=4)
        for kind in dict.fromkeys(r.pair_kind for r in result.rows):
            for method in dict.fromkeys(r.method for r in result.rows):
                curve = [r for r in result.rows if (r.pair_kind, r.method) == (kind, method)]
                table.add_row(kind, method, *(f"{100 * r.accuracy:.1f}" for r in curve))
        console.print(table)
        console.print(f"results: {out}/accuracy.csv, {out}/accuracy.png, classifier-*.json")

"""Commands: ``demo``, ``fit-distributed`` and ``calibrate-distributed`` (Dask scale-out)."""

from __future__ import annotations

from pathlib import Path

import typer

from hyperdrive.cli import _options as _opt


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""

    @app.command("demo", cls=_opt.RegistryHelp)
    def demo(
        out: Path = typer.Option(Path("hyperdrive-demo"), "--out", help="Output folder."),
        preset: str = typer.Option("demo", "--preset", callback=_opt.DEMO_PRESETS, help="{DEMO_PRESETS}"),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of every simulation and training."),
        device: str = typer.Option(
            "cpu", "--device", callback=_opt.DEVICES, help="{DEVICES}: where the per-pixel MLPs train."
        ),
    ) -> None:
        """Simulate, train, evaluate, calibrate a drive, map terrain and write report.html under OUT."""
        from hyperdrive._extras import require_extra

        require_extra("demo")  # one line naming the [demo] extra, not the first module that is missing
        from hyperdrive.demo.report import plain_summary
        from hyperdrive.demo.run import run_demo

        result = run_demo(out, preset=preset, seed=seed, show_progress=True, device=device)
        typer.echo(f"demo finished in {sum(result.stage_seconds.values()):.1f} s")
        for label, value in plain_summary(result.summary):
            typer.echo(f"  {label}: {value}")
        typer.echo(f"report: {result.report.resolve()}")

    @app.command("fit-distributed", cls=_opt.RegistryHelp)
    def fit_distributed(
        campaign: Path = typer.Argument(..., help="Campaign store (zarr)."),
        out: Path = typer.Option(..., "--out", help="Model file to write."),
        workers: int | None = typer.Option(None, "--workers", min=1, help="Start a local cluster of N processes."),
        scheduler: str | None = typer.Option(None, "--scheduler", help="Address of a running Dask scheduler."),
        threads: int | None = typer.Option(
            None, "--threads", min=1, help="Start a local cluster of N threads in this process (starts in <1 s)."
        ),
        tile_rows: int = typer.Option(64, "--tile-rows", min=1, help="Pixel tile height per task [px]."),
        tile_cols: int | None = typer.Option(
            None, "--tile-cols", min=1, help="Pixel tile width per task [px] (default: the cube's width)."
        ),
        split: str = typer.Option("random", "--split", callback=_opt.SPLITS, help="{SPLITS}"),
        no_augment: bool = typer.Option(False, "--no-augment", help="Disable augmentation."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of split and augmentation."),
    ) -> None:
        """Fit the per-pixel MLR model tile by tile on Dask (identical to 'hyperdrive train --method mlr')."""
        from hyperdrive.pipeline.distributed.run import fit_mlr_distributed

        fit_mlr_distributed(
            campaign, split=split, augment=not no_augment, seed=seed, tile_rows=tile_rows, tile_cols=tile_cols,
            workers=workers, scheduler=scheduler, threads=threads, out=out,
        )  # fmt: skip
        typer.echo(f"model: {out}")

    @app.command("calibrate-distributed")
    def calibrate_distributed(
        model: Path = typer.Argument(..., help="White-model file."),
        stores: list[Path] = typer.Argument(..., help="Recorded stores (campaign layout), one task per frame chunk."),
        out: Path = typer.Option(..., "--out", help="Folder for <store>.reflectance.zarr outputs."),
        workers: int | None = typer.Option(None, "--workers", min=1, help="Start a local cluster of N processes."),
        scheduler: str | None = typer.Option(None, "--scheduler", help="Address of a running Dask scheduler."),
        threads: int | None = typer.Option(
            None, "--threads", min=1, help="Start a local cluster of N threads in this process (starts in <1 s)."
        ),
        chunk: int = typer.Option(16, "--chunk", min=1, help="Frames per task."),
        dark_scaling: str = typer.Option(
            "paper",
            "--dark-scaling",
            callback=_opt.DARK_SCALINGS,
            help="paper (eq. 11: dark scales with exposure) | fixed (dark is a bias)",
        ),
    ) -> None:
        """Reflectance of every frame of each store, partitioned by frame, written as zarr."""
        from hyperdrive.pipeline.distributed.run import calibrate_store_distributed, dask_client

        out.mkdir(parents=True, exist_ok=True)
        with dask_client(workers=workers, scheduler=scheduler, threads=threads) as client:
            for store in stores:
                target = out / f"{store.name.removesuffix('.zarr')}.reflectance.zarr"
                calibrate_store_distributed(model, store, target, chunk=chunk, client=client, dark_scaling=dark_scaling)
                typer.echo(f"{store} -> {target}")

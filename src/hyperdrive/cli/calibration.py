"""``hyperdrive train`` and ``hyperdrive evaluate``: white-reference models (paper Sec. IV, Table III)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from hyperdrive.cli import _options as _opt
from hyperdrive.errors import ConfigurationError

# The choices of --method, --split, --device, --features, --dark and --augment-mode are their
# registries' names (hyperdrive.cli._options), checked on use and listed by --help.


def train(
    campaign: Annotated[Path, typer.Argument(help="Campaign zarr store.")],
    method: Annotated[
        str, typer.Option("--method", callback=_opt.WHITE_MODELS, help="White model: {WHITE_MODELS}.")
    ] = "mlr",
    out: Annotated[Path, typer.Option("--out", help="Model file to write (.npz).")] = Path("white_model.npz"),
    split: Annotated[
        str, typer.Option("--split", callback=_opt.SPLITS, help="{SPLITS} (random: 80/10/10).")
    ] = "random",
    no_augment: Annotated[bool, typer.Option("--no-augment", help="Turn augmentation off.")] = False,
    augment_mode: Annotated[
        str,
        typer.Option(
            "--augment-mode",
            callback=_opt.AUGMENT_MODES,
            help="{AUGMENT_MODES} (common: one input/output scale; paper: independent + zeroing).",
        ),
    ] = "common",
    features: Annotated[
        str,
        typer.Option(
            "--features",
            callback=_opt.FEATURES,
            help="default (the method's) | {FEATURE_KINDS} (nearest: eqs. 4–5; response: XML-weighted).",
        ),
    ] = "default",
    dark: Annotated[
        str,
        typer.Option(
            "--dark",
            callback=_opt.DARK_MODES,
            help="{DARK_MODES} (model: exposure + temperature; min: the paper's minimum).",
        ),
    ] = "auto",
    white_reflectance: Annotated[
        str,
        typer.Option(
            "--white-reflectance", help="Certified white reflectance: a number, a certificate CSV, or 'none'."
        ),
    ] = "0.99",
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of split, augmentation and init.")] = 0,
    device: Annotated[str, typer.Option("--device", callback=_opt.DEVICES, help="{DEVICES} (used by mlp).")] = "cpu",
) -> None:
    """Train a white-reference model on a campaign and save it."""
    from hyperdrive.calibration.augment import AugmentConfig
    from hyperdrive.calibration.models import train_white_model

    rho: Any
    if white_reflectance.lower() == "none":
        rho = None
    else:
        try:
            rho = float(white_reflectance)
        except ValueError:
            rho = Path(white_reflectance)
            if not rho.is_file():
                raise ConfigurationError(
                    f"--white-reflectance {white_reflectance!r} is neither a number nor a certificate file"
                ) from None
    model = train_white_model(
        campaign, method, split=split, augment=AugmentConfig(enabled=not no_augment, mode=augment_mode), seed=seed,
        device=device, show_progress=True, features=None if features == "default" else features, dark=dark,
        white_reflectance=rho,
    )  # fmt: skip
    path = model.save(out)
    rows, cols, bands = model.cube_shape
    n_train = model.metrics["n_train_rows"]
    typer.echo(
        f"trained {method} on {campaign} ({rows}×{cols}×{bands}, {n_train} training rows, split {split}) "
        f"in {model.metrics.get('train_seconds', 0.0):.1f} s → {path} ({model.size_bytes_per_pixel():.0f} B/pixel)"
    )


def _fmt(value: Any, digits: str = ".3g") -> str:
    return "—" if value is None else format(float(value), digits)


def evaluate(
    campaign: Annotated[Path, typer.Argument(help="Campaign zarr store.")],
    model: Annotated[Path, typer.Argument(help="Model file from 'hyperdrive train'.")],
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the numbers as JSON.")] = None,
    subset: Annotated[str, typer.Option("--subset", help="test (held out), val, train or all.")] = "test",
) -> None:
    """Table III of a model: MSE, MAE, SAM (mean and σ over pixels), size per pixel, inference time."""
    from rich.console import Console
    from rich.table import Table

    from hyperdrive._util import atomic_path
    from hyperdrive.calibration.evaluate import SUBSETS, evaluate_white_model
    from hyperdrive.calibration.models import load_white_model
    from hyperdrive.io.campaign import open_campaign

    if subset not in SUBSETS:
        raise ConfigurationError(f"--subset {subset!r} is not one of {', '.join(SUBSETS)}")
    white_model = load_white_model(model)
    result = evaluate_white_model(white_model, open_campaign(campaign), subset=subset)
    table = Table(
        title=f"{result.kind} · {result.camera}/{result.spectrometer} · {subset} ({result.n_samples} samples)"
    )
    for col in ("target", "MSE", "σ(MSE)", "MAE", "σ(MAE)", "SAM [rad]", "σ(SAM)", "size/pixel [B]", "inference [ms]"):
        table.add_column(col, justify="right")
    rows = [("recorded", result.noisy)] + ([("noise-free", result.truth)] if result.truth is not None else [])
    for label, s in rows:
        d = s.to_dict()
        table.add_row(
            label,
            _fmt(d["mse"]),
            _fmt(d["mse_std"]),
            _fmt(d["mae"]),
            _fmt(d["mae_std"]),
            _fmt(d["sam"], ".4f"),
            _fmt(d["sam_std"], ".4f"),
            f"{result.size_bytes_per_pixel:.0f}",
            f"{1e3 * result.inference_seconds:.2f}",
        )
    Console(file=sys.stdout, width=160).print(table)
    if json_out is not None:
        with atomic_path(json_out) as tmp:
            tmp.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        typer.echo(f"wrote {json_out}")


def register(app: typer.Typer) -> None:
    """Add ``train`` and ``evaluate`` to ``app``."""
    app.command("train", cls=_opt.RegistryHelp)(train)
    app.command("evaluate")(evaluate)

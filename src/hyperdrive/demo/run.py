"""``hyperdrive demo``: from simulated raw data to terrain maps and an HTML report, in one call.

Stages (:data:`STAGES`, run in order, each timed and shown with a progress line), each one call
into the library:

1. ``campaigns`` — ``simulate_campaign`` for the VNIR and the SWIR camera;
2. ``models`` — ``train_white_model`` for ``mlr``, ``mlp`` (epochs capped per preset,
   :data:`MLP_MAX_EPOCHS`) and ``lowrank``, both cameras;
3. ``evaluate`` — ``evaluate_white_model``: Table III against the noisy held-out cubes and against
   the noise-free white; the model with the lowest noise-free MSE is each camera's *best* model;
4. ``simulate`` — ``simulate_drive`` (frames from 07:30 to 17:00, so the light changes) and
   ``simulate_testbed``;
5. ``calibrate`` — ``calibrate_run`` on the drive and the testbed with the best models;
6. ``register`` — one ``Registrar`` per recording (the first registered frame is written);
7. ``vegetation`` — NDVI + Otsu on calibrated and raw cubes, IoU against truth;
8. ``targets`` — Spectralon and grey tiles vs naive min–max (eq. 1) with a fixed white;
9. ``moisture`` — band-pair search (eq. 16), regression and classes on the testbed;
10. ``report`` — ``report.html`` + ``summary.json``.

Everything is written under ``out``; nothing is opened.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hyperdrive.demo.stages import (
    DEMO_FRAMES,
    METHODS,
    MLP_MAX_EPOCHS,
    DemoState,
    stage_calibrate,
    stage_campaigns,
    stage_evaluate,
    stage_models,
    stage_register,
    stage_simulate,
)
from hyperdrive.demo.terrain import stage_moisture, stage_targets, stage_vegetation
from hyperdrive.errors import ConfigurationError

__all__ = ["DEMO_FRAMES", "METHODS", "MLP_MAX_EPOCHS", "STAGES", "DemoResult", "run_demo"]


@dataclass
class DemoResult:
    """What the demo wrote and measured.

    Attributes
    ----------
    out : Path
        Output folder.
    report : Path
        ``report.html``.
    summary : dict
        Key numbers (also in ``summary.json``).
    stage_seconds : dict stage → float [s]
    """

    out: Path
    report: Path
    summary: dict[str, Any]
    stage_seconds: dict[str, float] = field(default_factory=dict)


def _clean(value: Any) -> Any:
    """JSON-safe copy: NaN/inf → None, numpy scalars → Python, tuples → lists."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _stage_report(st: DemoState) -> Path:
    from hyperdrive.demo.report import demo_sections, summary_rows
    from hyperdrive.report import write_report

    doc = {
        "preset": st.preset,
        "seed": st.seed,
        "summary": st.summary,
        "table3": st.table,
        "vegetation": st.figures.get("ndvi_rows", []),
        "targets": st.figures.get("target_rows", []),
        "notes": st.notes,
    }
    (st.out / "summary.json").write_text(json.dumps(_clean(doc), indent=1), encoding="utf-8")
    return write_report(st.out / "report.html", "hyperdrive demo report", demo_sections(st), summary=summary_rows(st))


#: the demo's stages in order: name → function of the shared state
STAGES: dict[str, Callable[[DemoState], Any]] = {
    "campaigns": stage_campaigns,
    "models": stage_models,
    "evaluate": stage_evaluate,
    "simulate": stage_simulate,
    "calibrate": stage_calibrate,
    "register": stage_register,
    "vegetation": stage_vegetation,
    "targets": stage_targets,
    "moisture": stage_moisture,
    "report": _stage_report,
}


def run_demo(
    out: str | Path = "hyperdrive-demo",
    *,
    preset: str = "demo",
    seed: int = 0,
    show_progress: bool = True,
    device: str = "cpu",
) -> DemoResult:
    """Run every stage of the demo and write its outputs under ``out``.

    Parameters
    ----------
    out : str or Path
        Output folder (created; existing demo outputs are overwritten).
    preset : {"tiny", "demo", "paper"}
        Sizes of the simulated data (see ``simulation.presets``), drive frames and the MLP epoch cap.
    seed : int
        Seeds every simulation and training; same seed → same numbers.
    show_progress : bool
        One status line per stage on stderr (plus the library's progress bars).
    device : {"cpu", "cuda"}
        Where the per-pixel MLPs train (``train_white_model(device=...)``); ``"cuda"`` makes the
        ``paper`` preset practical (its MLP trainings take hours on 2 CPU cores).

    Returns
    -------
    DemoResult

    Examples
    --------
    >>> result = run_demo("demo-out", preset="tiny")  # doctest: +SKIP
    >>> result.summary["ndvi_iou_calibrated"]  # doctest: +SKIP
    """
    if preset not in MLP_MAX_EPOCHS:
        raise ConfigurationError(f"unknown demo preset {preset!r}; choose one of {sorted(MLP_MAX_EPOCHS)}")
    from hyperdrive.calibration.models import DEVICES

    if device not in DEVICES:
        raise ConfigurationError(f"unknown device {device!r}; choose one of {', '.join(DEVICES)}")
    if device == "cuda":
        from hyperdrive.calibration.models.mlp import require_cuda

        require_cuda()  # before anything is simulated or written
    from hyperdrive._extras import require_extra

    require_extra("demo")  # the simulator, the MLP's CPU kernels and the report: before any work
    from rich.console import Console

    out_p = Path(out)
    out_p.mkdir(parents=True, exist_ok=True)
    st = DemoState(out_p, preset, int(seed), show_progress, device)
    seconds: dict[str, float] = {}
    report = out_p / "report.html"
    console = Console(stderr=True, quiet=not show_progress)
    for k, (name, fn) in enumerate(STAGES.items(), start=1):
        start = time.perf_counter()
        if name == "report":
            st.summary["stage_seconds"] = {s: round(v, 1) for s, v in seconds.items()}
            st.summary["demo_seconds_before_report"] = round(sum(seconds.values()), 1)
        value = fn(st)
        seconds[name] = time.perf_counter() - start
        console.print(f"[{k}/{len(STAGES)}] {name}: {seconds[name]:.1f} s")
        if name == "report":
            report = value
    return DemoResult(out_p, report, _clean(st.summary), seconds)

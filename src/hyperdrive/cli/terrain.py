"""Commands ``hyperdrive register``, ``hyperdrive ndvi``, ``hyperdrive moisture fit|predict`` (thin wrappers)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from hyperdrive.cli import _options as _opt
from hyperdrive.cli._options import finite
from hyperdrive.errors import ConfigurationError, FileFormatError, InputError
from hyperdrive.io.cubefile import CUBE_FORMATS, CUBE_SUFFIXES, load_cube_file, read_npy, write_cube


def _read_rgb(path: Path) -> np.ndarray:
    if path.suffix == ".npy":
        rgb = read_npy(path, "RGB image")
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise FileFormatError(f"{path}: an RGB image is (rows, cols, 3), got shape {rgb.shape}")
        return rgb
    if not path.is_file():
        raise FileFormatError(f"{path}: no such RGB image file")
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileFormatError(f"{path}: not a readable image (jpg/png) or .npy")
    return np.asarray(img[..., ::-1])  # BGR → RGB


def _write_png(path: Path, rgb: np.ndarray) -> None:
    import cv2

    from hyperdrive._util import atomic_path

    img = np.ascontiguousarray(rgb[..., ::-1]) if rgb.ndim == 3 else rgb
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise FileFormatError(f"{path}: could not write PNG")


def _colour(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    import cv2

    finite = np.isfinite(values)
    scaled = np.clip((np.where(finite, values, lo) - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(scaled, cv2.COLORMAP_VIRIDIS)
    bgr[~finite] = 0
    return np.asarray(bgr[..., ::-1])


def _save_record(path: Path, cube: np.ndarray, wl: np.ndarray, units: str, meta: dict[str, Any], fmt: str) -> Path:
    from hyperdrive.io.npzio import CubeRecord

    rec = CubeRecord(np.ascontiguousarray(cube), wl, units=units, metadata=meta)
    return write_cube(path.with_suffix(CUBE_FORMATS[fmt].suffix), rec)[0]


#: cameras whose wavelengths a plain ``.npy`` cube gets, by band count: one camera or the registered pair
_NPY_CAMERAS = ("vnir", "swir", "vnir+swir")


def _homographies(paths: list[Path] | None, binning: int) -> tuple[np.ndarray, np.ndarray]:
    from hyperdrive.registration.homography import load_homographies, load_homography, scale_homography

    if paths:
        if len(paths) != 2:
            raise ConfigurationError("--homography takes two files: VNIR→RGB then SWIR→RGB")
        pair = (load_homography(paths[0]), load_homography(paths[1]))
    else:
        pair = load_homographies()
    if binning != 1:
        pair = (
            scale_homography(pair[0], cube_binning=binning, rgb_scale=binning),
            scale_homography(pair[1], cube_binning=binning, rgb_scale=binning),
        )
    return pair


def register_command(
    inputs: Annotated[
        list[Path], typer.Argument(help="VNIR SWIR cube files ({CUBE_SUFFIXES}), or one calibrated run folder")
    ],
    out: Annotated[Path, typer.Option("--out", help="Output cube file (single frame) or folder (run)")],
    rgb: Annotated[
        Path | None, typer.Option("--rgb", help="RGB image (single frame) or folder of <frame>.jpg (run)")
    ] = None,
    homography: Annotated[
        list[Path] | None, typer.Option("--homography", help="VNIR→RGB and SWIR→RGB 3×3 text files (give twice)")
    ] = None,
    binning: Annotated[int, typer.Option(help="Cubes and RGB frame reduced by this factor (simulated presets)")] = 1,
    interpolation: Annotated[str, typer.Option(callback=_opt.INTERPOLATIONS, help="{INTERPOLATIONS}")] = "linear",
    fmt: Annotated[
        str, typer.Option("--format", callback=_opt.CUBE_FORMATS, help="Output cubes: {CUBE_FORMATS}")
    ] = "npz",
) -> None:
    """Warp VNIR + SWIR cubes into the RGB frame and crop to their common rectangle (33-band cube)."""
    from hyperdrive.registration import Registrar

    if binning < 1:
        raise InputError(f"--binning must be ≥ 1, got {binning}")
    from hyperdrive.registration.homography import RGB_NATIVE_SHAPE

    pair = _homographies(homography, binning)
    rgb_shape = (RGB_NATIVE_SHAPE[0] // binning, RGB_NATIVE_SHAPE[1] // binning)
    if len(inputs) == 1 and inputs[0].is_dir():
        _register_run(inputs[0], out, rgb, pair, rgb_shape, interpolation, fmt)
        return
    if len(inputs) != 2:
        raise ConfigurationError("give two cube files (VNIR then SWIR) or one calibrated run folder")
    v, wl_v, units = load_cube_file(inputs[0], default_camera="vnir")
    s, wl_s, _ = load_cube_file(inputs[1], default_camera="swir")
    image = _read_rgb(rgb) if rgb is not None else None
    if image is not None:
        rgb_shape = (image.shape[0], image.shape[1])
    reg = Registrar(
        v.shape, s.shape, rgb_shape, pair, interpolation=interpolation, vnir_wavelength_nm=wl_v, swir_wavelength_nm=wl_s
    )
    res = reg(v, s, rgb=image)
    meta = {"box": list(res.box), "vnir": str(inputs[0]), "swir": str(inputs[1]), "rgb_shape": list(rgb_shape)}
    written = _save_record(out, res.cube, res.wavelength_nm, units, meta, fmt)
    if res.rgb is not None:
        _write_png(written.with_name(written.stem + "_rgb.png"), np.asarray(res.rgb))
    typer.echo(
        f"registered {res.cube.shape[0]}×{res.cube.shape[1]}×{res.cube.shape[2]} cube, box {res.box} → {written}"
    )


def _register_run(
    run: Path,
    out: Path,
    rgb_dir: Path | None,
    pair: tuple[np.ndarray, np.ndarray],
    rgb_shape: tuple[int, int],
    interpolation: str,
    fmt: str,
) -> None:
    from hyperdrive._util import atomic_path, progress
    from hyperdrive.registration import Registrar

    vdir, sdir = run / "VNIR_REFLECTANCE", run / "SWIR_REFLECTANCE"
    if not vdir.is_dir() or not sdir.is_dir():
        raise FileFormatError(f"{run}: not a calibrated run (needs VNIR_REFLECTANCE/ and SWIR_REFLECTANCE/)")

    def frames(d: Path) -> dict[str, Path]:
        cubes = {p.stem: p for p in sorted(d.iterdir()) if p.suffix in CUBE_SUFFIXES}
        # an ENVI cube's validity mask is <frame>_mask.hdr beside <frame>.hdr: not a frame
        return {k: p for k, p in cubes.items() if not (k.endswith("_mask") and k.removesuffix("_mask") in cubes)}

    fv, fs = frames(vdir), frames(sdir)
    names = sorted(set(fv) & set(fs))
    if not names:
        raise FileFormatError(f"{run}: no frame has both a VNIR and a SWIR reflectance cube")
    if rgb_dir is not None:
        if not rgb_dir.is_dir():
            raise InputError(f"--rgb {rgb_dir}: not a folder; a run takes the folder of <frame>.jpg images")
        if not any((rgb_dir / f"{name}.jpg").is_file() for name in names):
            raise InputError(f"--rgb {rgb_dir}: holds no <frame>.jpg of the run's frames (e.g. {names[0]}.jpg)")
    registrars: dict[tuple[Any, ...], Registrar] = {}
    done: dict[str, Any] = {}
    for name in progress(names, total=len(names), description="registering"):
        v, wl_v, units = load_cube_file(fv[name], default_camera="vnir")
        s, wl_s, _ = load_cube_file(fs[name], default_camera="swir")
        key = (v.shape, s.shape, None if wl_v is None else tuple(wl_v), None if wl_s is None else tuple(wl_s))
        if key not in registrars:
            registrars[key] = Registrar(
                v.shape,
                s.shape,
                rgb_shape,
                pair,
                interpolation=interpolation,
                vnir_wavelength_nm=wl_v,
                swir_wavelength_nm=wl_s,
            )
        image = None
        if rgb_dir is not None and (rgb_dir / f"{name}.jpg").is_file():
            image = _read_rgb(rgb_dir / f"{name}.jpg")
        res = registrars[key](v, s, rgb=image)
        (out / "REGISTERED").mkdir(parents=True, exist_ok=True)  # only once a frame registered: no empty folder
        written = _save_record(
            out / "REGISTERED" / name, res.cube, res.wavelength_nm, units, {"box": list(res.box)}, fmt
        )
        if res.rgb is not None:
            _write_png(out / "REGISTERED" / f"{name}_rgb.png", np.asarray(res.rgb))
        done[name] = {"output": written.name, "box": list(res.box), "shape": list(res.cube.shape)}
    manifest = {
        "source_run": str(run),
        "homographies": {"vnir_to_rgb": pair[0].tolist(), "swir_to_rgb": pair[1].tolist()},
        "rgb_shape": list(rgb_shape),
        "frames": done,
        "skipped": sorted(set(fv) ^ set(fs)),
    }
    with atomic_path(out / "registration.json") as tmp:  # written last, whole or not at all
        tmp.write_text(json.dumps(manifest, indent=2))
    typer.echo(f"registered {len(done)} frames → {out / 'REGISTERED'}")


def ndvi_command(
    cube: Annotated[Path, typer.Argument(help="Registered (or single-camera) cube: {CUBE_SUFFIXES}")],
    out: Annotated[Path, typer.Option("--out", help="Output folder")],
    method: Annotated[str, typer.Option(callback=_opt.THRESHOLD_METHODS, help="{THRESHOLD_METHODS}")] = "otsu",
) -> None:
    """NDVI (eq. 15) and the Otsu vegetation mask, as PNG (viewing) and npz (data)."""
    from hyperdrive._util import atomic_path
    from hyperdrive.terrain.segmentation import vegetation_mask

    data, wl, _ = load_cube_file(cube, default_camera=_NPY_CAMERAS)
    if wl is None:
        raise FileFormatError(f"{cube}: no wavelengths; use a labelled cube file or a 24- or 33-band .npy")
    seg = vegetation_mask(data, wl, method=method)
    out.mkdir(parents=True, exist_ok=True)
    stem = cube.stem
    with atomic_path(out / f"{stem}_ndvi.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, ndvi=seg.ndvi, vegetation=seg.mask, thresholds=seg.thresholds)
    _write_png(out / f"{stem}_ndvi.png", _colour(seg.ndvi, -1.0, 1.0))
    _write_png(out / f"{stem}_vegetation.png", (seg.mask * np.uint8(255)).astype(np.uint8))
    typer.echo(f"NDVI threshold {seg.threshold:.3f}: {seg.mask.mean():.1%} vegetation → {out}")


moisture_app = typer.Typer(help="Soil moisture: fit index → moisture models, predict maps.", no_args_is_help=True)


def _read_boxes(path: Path) -> list[dict[str, Any]]:
    """boxes.json → [{'id': int, 'moisture_pct': float (probe mean, else the stated value), 'class': str | None}]."""

    def bad(what: str) -> FileFormatError:
        return FileFormatError(
            f"{path}: {what}; expected {{'boxes': [{{'id': int, 'moisture_pct': number | "
            "'probe_readings_pct': [numbers], 'class'?: str}]}"
        )

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise bad(f"not readable JSON ({exc})") from None
    boxes = doc.get("boxes") if isinstance(doc, dict) else None
    if not isinstance(boxes, list) or not boxes:
        raise bad("no non-empty 'boxes' list")

    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))

    out: list[dict[str, Any]] = []
    for k, box in enumerate(boxes):
        if not isinstance(box, dict):
            raise bad(f"box #{k} is not an object")
        box_id, probes, pct, cls = (
            box.get("id"),
            box.get("probe_readings_pct"),
            box.get("moisture_pct"),
            box.get("class"),
        )
        if not isinstance(box_id, int) or isinstance(box_id, bool) or box_id < 1:
            raise bad(f"box #{k}: 'id' {box_id!r} is not an integer ≥ 1 (0 marks pixels outside the boxes)")
        if probes:
            if not isinstance(probes, list) or not all(number(v) for v in probes):
                raise bad(f"box {box_id}: 'probe_readings_pct' is not a list of finite numbers")
            moisture = float(np.mean(probes))
        elif pct is not None and number(pct):
            moisture = float(pct)
        else:
            raise bad(f"box {box_id}: neither 'probe_readings_pct' nor a finite 'moisture_pct'")
        if cls is not None and not isinstance(cls, str):
            raise bad(f"box {box_id}: 'class' {cls!r} is not a string")
        out.append({"id": box_id, "moisture_pct": moisture, "class": cls or None})
    ids = [b["id"] for b in out]
    if len(set(ids)) != len(ids):
        raise bad(f"box ids repeat ({ids})")
    return out


@moisture_app.command("fit", cls=_opt.RegistryHelp)
def moisture_fit_command(
    cubes: Annotated[list[Path], typer.Argument(help="Registered cubes of the testbed ({CUBE_SUFFIXES})")],
    masks: Annotated[list[Path], typer.Option("--mask", help="Box-id mask .npy per cube (0 = outside), same order")],
    boxes: Annotated[
        Path,
        typer.Option(
            "--boxes", help="boxes.json: {'boxes': [{'id', 'moisture_pct' | 'probe_readings_pct', 'class'?}]}"
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Model JSON file")],
    soil: Annotated[str, typer.Option(help="Terrain label of these boxes")] = "sand",
    band_pair: Annotated[
        tuple[float, float] | None, typer.Option(help="Fixed index bands A B [nm]; default: eq. 16 search")
    ] = None,
    dry_max_pct: Annotated[
        float, typer.Option(callback=finite(0.0, unit="%"), help="Boxes without 'class': dry up to this moisture [%]")
    ] = 8.0,
    saturated_min_pct: Annotated[
        float, typer.Option(callback=finite(0.0, unit="%"), help="… saturated from this moisture [%]")
    ] = 40.0,
    append: Annotated[
        bool, typer.Option("--append", help="Add to an existing model file (same soil replaced)")
    ] = False,
) -> None:
    """Fit the moisture regression and the dry/moist/saturated thresholds from labelled boxes."""
    from hyperdrive.terrain.moisture import SoilMoistureModels, fit_moisture_model, load_moisture_models

    if len(masks) != len(cubes):
        raise ConfigurationError(f"give one --mask per cube ({len(cubes)} cubes, {len(masks)} masks)")
    if band_pair is not None and not all(np.isfinite(band_pair) & (np.asarray(band_pair) > 0)):
        raise InputError(f"--band-pair {band_pair[0]} {band_pair[1]}: give two finite wavelengths > 0 [nm]")
    spec = _read_boxes(boxes)
    pixels: dict[int, list[np.ndarray]] = {b["id"]: [] for b in spec}
    wl = None
    for cube_path, mask_path in zip(cubes, masks, strict=True):
        cube, wl_c, _ = load_cube_file(cube_path, default_camera=_NPY_CAMERAS)
        if wl_c is None:
            raise FileFormatError(f"{cube_path}: no wavelengths; use labelled registered cubes or 33-band .npy")
        wl = wl_c
        mask = read_npy(mask_path, "box-id mask")
        if mask.shape != cube.shape[:2]:
            raise InputError(f"{mask_path}: mask shape {mask.shape} differs from the cube's {cube.shape[:2]}")
        for k in pixels:
            p = cube[mask == k]
            pixels[k].append(p[np.isfinite(p).all(axis=1)])
    assert wl is not None
    data, labels = [], []
    for b in spec:
        m = b["moisture_pct"]
        data.append((np.concatenate(pixels[b["id"]]), m))
        labels.append(b["class"] or ("dry" if m <= dry_max_pct else "saturated" if m >= saturated_min_pct else "moist"))
    model, search = fit_moisture_model(data, wl, band_pair_nm=band_pair, class_labels=labels, soil=soil)
    models = dict(load_moisture_models(out).models) if append and out.exists() else {}
    models[soil] = model
    SoilMoistureModels(models).save(out)
    how = "eq. 16 search" if search is not None else "given"
    typer.echo(
        f"{soil}: index ({model.band_a_nm:.0f} − {model.band_b_nm:.0f}) nm ({how}), moisture = {model.slope:.2f}·index "
        f"+ {model.intercept:.2f} %, R² {model.r2:.3f}, RMSE {model.rmse_pct:.2f} %, class thresholds "
        f"{[round(t, 2) for t in model.class_thresholds_pct]} % → {out}"
    )


@moisture_app.command("predict", cls=_opt.RegistryHelp)
def moisture_predict_command(
    cube: Annotated[Path, typer.Argument(help="Registered cube ({CUBE_SUFFIXES})")],
    model: Annotated[Path, typer.Option("--model", help="Model JSON from 'moisture fit'")],
    out: Annotated[Path, typer.Option("--out", help="Output folder")],
    soil: Annotated[str, typer.Option(help="Which soil's model to apply")] = "sand",
) -> None:
    """Moisture map [%] and dry/moist/saturated classes, as PNG (viewing) and npz (data)."""
    from hyperdrive._util import atomic_path
    from hyperdrive.terrain.moisture import load_moisture_models

    m = load_moisture_models(model)[soil]
    data, wl, _ = load_cube_file(cube, default_camera=_NPY_CAMERAS)
    if wl is None:
        raise FileFormatError(f"{cube}: no wavelengths; use a labelled registered cube or a 33-band .npy")
    moisture = m.predict(data, wl)
    arrays: dict[str, np.ndarray] = {"moisture_pct": moisture}
    if m.class_thresholds_pct:
        arrays["moisture_class"] = m.classify(moisture)
        arrays["class_names"] = np.array(m.class_names)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / f"{cube.stem}_moisture.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    _write_png(out / f"{cube.stem}_moisture.png", _colour(moisture, 0.0, 50.0))
    typer.echo(f"moisture {np.nanmin(moisture):.1f}–{np.nanmax(moisture):.1f} % ({soil} model) → {out}")


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command("register", cls=_opt.RegistryHelp)(register_command)
    app.command("ndvi", cls=_opt.RegistryHelp)(ndvi_command)
    app.add_typer(moisture_app, name="moisture")

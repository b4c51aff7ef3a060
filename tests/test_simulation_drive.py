"""Tests of hyperdrive.simulation.drive: dataset layout, determinism, geometry, radiometry, errors."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from hyperdrive.cli import run
from hyperdrive.errors import ConfigurationError, InputError
from hyperdrive.registration.homography import load_homography, scale_homography
from hyperdrive.simulation import sun
from hyperdrive.simulation.dataset_writer import instance_labels, segmentation_image
from hyperdrive.simulation.drive import Renderer, footprint_points, simulate_drive
from hyperdrive.simulation.materials import material_reflectance
from hyperdrive.simulation.scenes import (
    MATERIAL_IDS,
    MAX_MOISTURE_PCT,
    PALETTE,
    SceneSample,
    finish_sample,
)

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

#: tiny preset (binning 8) shapes
VNIR_SHAPE, SWIR_SHAPE, RGB_SHAPE = (26, 50, 24), (21, 26, 9), (256, 308)
#: share of the overlap where warped cube labels must agree with the RGB labels
LABEL_AGREEMENT = 0.95
#: Spectralon reflectance of the shipped library in the VNIR range, and tolerance
SPECTRALON, SPECTRALON_TOL = 0.99, 0.01
METADATA_KEYS = {
    "timestamp_ns",
    "vnir_integration_time_ms",
    "swir_integration_time_ms",
    "vis_nir_integration_time_ms",
    "nir_integration_time_ms",
    "spectrometer_timestamp_ns",
    "binning",
    "rgb_shape",
    "vnir_shape",
    "swir_shape",
    "unit_seed",
    "preset",
    "temperature_c",
}


@pytest.fixture(scope="module")
def drive_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_drive(tmp_path_factory.mktemp("drive") / "a", frames=2, preset="tiny", seed=0, show_progress=False)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_layout_and_shapes(drive_dir: Path) -> None:
    manifest = json.loads((drive_dir / "drive.json").read_text())
    assert manifest["frames"] == ["sim_drive_0000", "sim_drive_0001"]
    assert manifest["binning"] == 8
    materials = json.loads((drive_dir / "TRUTH" / "materials.json").read_text())
    assert materials[str(MATERIAL_IDS["spectralon"])] == "spectralon"
    for name in manifest["frames"]:
        vnir = np.load(drive_dir / "VNIR_RAW" / f"{name}.npy")
        swir = np.load(drive_dir / "SWIR_RAW" / f"{name}.npy")
        assert (vnir.shape, vnir.dtype, swir.shape, swir.dtype) == (VNIR_SHAPE, np.float32, SWIR_SHAPE, np.float32)
        assert vnir.max() < 1023
        assert swir.max() < 8191
        assert cv2.imread(str(drive_dir / "RGB_RAW" / f"{name}.jpg")).shape == (*RGB_SHAPE, 3)
        assert cv2.imread(str(drive_dir / "SEGMENTATIONS_RAW" / f"{name}_labeled.jpg")).shape == (*RGB_SHAPE, 3)
        spectra = np.load(drive_dir / "SOLAR_SPECTRA" / f"{name}.npy")
        assert (spectra.shape, spectra.dtype) == ((384,), np.float32)
        assert spectra.max() < 65535
        assert spectra[:256].max() > 1000  # the VIS-NIR spectrometer sees daylight
        meta = json.loads((drive_dir / "METADATA" / f"{name}.json").read_text())
        assert set(meta) >= METADATA_KEYS
        assert meta["vnir_shape"] == list(VNIR_SHAPE)
        assert abs(meta["spectrometer_timestamp_ns"] - meta["timestamp_ns"]) <= 20_000_000
        instances = json.loads((drive_dir / "INSTANCE_LABELS" / f"{name}.json").read_text())
        assert {i["material"] for i in instances["instances"]} >= {"spectralon", "checker_grey_1", "checker_grey_6"}
        truth = drive_dir / "TRUTH"
        for grid, shape in (("vnir", VNIR_SHAPE), ("swir", SWIR_SHAPE)):
            assert np.load(truth / f"{name}_{grid}_labels.npy").dtype == np.int16
            refl = np.load(truth / f"{name}_{grid}_reflectance.npy")
            assert (refl.shape, refl.dtype) == (shape, np.float32)
            assert np.load(truth / f"{name}_{grid}_moisture.npy").shape == shape[:2]
            assert np.load(truth / f"{name}_{grid}_shadow.npy").dtype == np.bool_
        assert np.load(truth / f"{name}_rgb_labels.npy").shape == RGB_SHAPE
    zenith = [
        json.loads((drive_dir / "METADATA" / f"{n}.json").read_text())["sun_zenith_deg"] for n in manifest["frames"]
    ]
    assert zenith[0] != zenith[1]  # the sun moves over the drive
    for camera in ("vnir", "swir"):
        expected = scale_homography(load_homography(camera), cube_binning=8, rgb_scale=8)
        np.testing.assert_allclose(manifest["homographies"][f"{camera}_to_rgb"], expected)


def test_same_seed_identical_bytes_other_seed_differs(drive_dir: Path, tmp_path: Path) -> None:
    again = simulate_drive(tmp_path / "b", frames=2, preset="tiny", seed=0, show_progress=False)
    assert _files(again) == _files(drive_dir)
    other = simulate_drive(tmp_path / "c", frames=1, preset="tiny", seed=1, show_progress=False)
    name = "VNIR_RAW/sim_drive_0000.npy"
    assert _files(other)[name] != _files(drive_dir)[name]


@pytest.mark.parametrize(("camera", "needed"), [("vnir", LABEL_AGREEMENT), ("swir", 0.9)])
def test_labels_register_through_the_homography(drive_dir: Path, camera: str, needed: float) -> None:
    h = np.array(json.loads((drive_dir / "drive.json").read_text())["homographies"][f"{camera}_to_rgb"])
    for name in ("sim_drive_0000", "sim_drive_0001"):
        cube_labels = np.load(drive_dir / "TRUTH" / f"{name}_{camera}_labels.npy").astype(np.float32)
        rgb_labels = np.load(drive_dir / "TRUTH" / f"{name}_rgb_labels.npy")
        warped = cv2.warpPerspective(cube_labels, h, RGB_SHAPE[::-1], flags=cv2.INTER_NEAREST, borderValue=-1)
        overlap = warped >= 0
        assert overlap.mean() > 0.3
        assert (warped[overlap] == rgb_labels[overlap]).mean() >= needed
        # a wrong mapping (e.g. the other camera's homography) must fail the same check
        other = np.array(
            json.loads((drive_dir / "drive.json").read_text())["homographies"][
                "swir_to_rgb" if camera == "vnir" else "vnir_to_rgb"
            ]
        )
        wrong = cv2.warpPerspective(cube_labels, other, RGB_SHAPE[::-1], flags=cv2.INTER_NEAREST, borderValue=-1)
        assert (wrong[wrong >= 0] == rgb_labels[wrong >= 0]).mean() < needed


def test_truth_reflectance_and_moisture(drive_dir: Path) -> None:
    for name in ("sim_drive_0000", "sim_drive_0001"):
        labels = np.load(drive_dir / "TRUTH" / f"{name}_vnir_labels.npy")
        refl = np.load(drive_dir / "TRUTH" / f"{name}_vnir_reflectance.npy")
        tile = labels == MATERIAL_IDS["spectralon"]
        pure = tile.copy()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                pure &= np.roll(tile, (dr, dc), axis=(0, 1))
        assert pure.sum() >= 4
        np.testing.assert_allclose(refl[pure], SPECTRALON, atol=SPECTRALON_TOL)
        moisture = np.load(drive_dir / "TRUTH" / f"{name}_vnir_moisture.npy")
        moist = np.isin(labels, [MATERIAL_IDS["soil"], MATERIAL_IDS["sand"]])
        assert np.all(np.isnan(moisture[~moist]))
        assert np.all((moisture[moist] >= 0) & (moisture[moist] <= MAX_MOISTURE_PCT))
        targets = labels <= MATERIAL_IDS["checker_grey_6"]
        assert not np.load(drive_dir / "TRUTH" / f"{name}_vnir_shadow.npy")[targets].any()


class _HalfShadowSand:
    """Flat dry sand everywhere; the left half of the RGB frame (x < 1232) in shadow."""

    heading_deg = 0.0

    def sample(self, x: np.ndarray, y: np.ndarray) -> SceneSample:
        label = np.full(x.shape, MATERIAL_IDS["sand"], dtype=np.int16)
        zeros = np.zeros(x.shape)
        return finish_sample(label, zeros, zeros, zeros, np.asarray(x < 1232.0))


def test_radiometry_matches_direct_and_diffuse_light() -> None:
    renderer = Renderer(binning=8)
    day = sun.DAYS["clear"]
    t = int(day.time_ns(12.0))
    frame = renderer.render(_HalfShadowSand(), "f", t, weather=day.weather, cloud=None, rng=np.random.default_rng(0))
    spectrum = sun.solar_spectrum(np.int64(t), weather=day.weather)
    sand = material_reflectance("sand")
    cam = renderer.cameras["vnir"]
    t_ms = frame.metadata["vnir_integration_time_ms"]
    lit = cam.band_signal(spectrum.global_horizontal, sand, t_ms)
    shaded = cam.band_signal(spectrum.diffuse_horizontal * 0.75, sand, t_ms)  # 25 % of the sky occluded
    shadow = frame.shadow["vnir"]
    assert shadow.any()
    assert (~shadow).any()
    signal = np.where(shadow[..., None], shaded, lit)
    expected = cam.expected_counts(signal, t_ms, frame.metadata["temperature_c"])
    counts = frame.cubes["vnir"]
    for mask in (shadow, ~shadow):
        ratio = counts[mask].mean(axis=0) / expected[mask].mean(axis=0)
        np.testing.assert_allclose(ratio, 1.0, atol=0.02)
    np.testing.assert_allclose(
        frame.reflectance["vnir"][~shadow],
        np.broadcast_to(lit / cam.band_signal(spectrum.global_horizontal, 1.0, t_ms), (int((~shadow).sum()), 24)),
        rtol=1e-5,
    )


def test_auto_exposure_lengthens_in_dim_light() -> None:
    renderer = Renderer(binning=8)
    day = sun.DAYS["wet"]
    dim = renderer.exposure_ms(sun.solar_spectrum(np.int64(day.time_ns(7.0)), weather=day.weather, cloud=6.0))
    bright = renderer.exposure_ms(sun.solar_spectrum(np.int64(sun.DAYS["clear"].time_ns(13.0))))
    # VNIR: Table I at full sun, longer in dim light
    assert bright["vnir"] == 0.5
    assert 0.5 < dim["vnir"] <= 2.0
    # SWIR: Spectralon reads ~5 % of full scale at 1 ms even at noon (paper Sec. V-A: 4.5 % at 1195 nm),
    # far below the fill the auto-exposure aims at, so it runs at its longest exposure all day
    assert bright["swir"] == dim["swir"] == 4.0


def test_footprint_points_are_pixel_centres() -> None:
    x, y = footprint_points("rgb", 1, slice(3, 5), supersample=1)
    assert x.shape == (2, 2464, 1)
    np.testing.assert_array_equal(y[:, 0, 0], [3.0, 4.0])
    np.testing.assert_array_equal(x[0, :3, 0], [0.0, 1.0, 2.0])
    xs, ys = footprint_points("swir", 2, slice(0, 1), supersample=2)
    # binned pixel 0 covers native pixels 0…1: the 2×2 points sit at native -0.0/1.0 before the mapping
    h = load_homography("swir")
    native = h @ np.array([1.0, 0.0, 1.0])
    assert xs[0, 0, 1] == pytest.approx(native[0] / native[2])
    assert ys[0, 0, 1] == pytest.approx(native[1] / native[2])


def test_instance_labels_and_segmentation_colours() -> None:
    labels = np.full((6, 8), MATERIAL_IDS["soil"], dtype=np.int16)
    labels[0:2, 0:2] = MATERIAL_IDS["spectralon"]
    labels[4:6, 5:8] = MATERIAL_IDS["spectralon"]
    record = instance_labels(labels, "x")
    tiles = [i for i in record["instances"] if i["material"] == "spectralon"]
    assert [(t["bbox"], t["area_px"]) for t in tiles] == [([0, 0, 2, 2], 4), ([4, 5, 6, 8], 6)]
    assert tiles[1]["centroid"] == [4.5, 6.0]
    soil = [i for i in record["instances"] if i["material"] == "soil"]
    assert len(soil) == 1
    assert soil[0]["area_px"] == 48 - 10
    image = segmentation_image(labels)
    assert tuple(image[0, 0]) == PALETTE["spectralon"]
    assert tuple(image[3, 3]) == PALETTE["soil"]


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="frames must be a positive integer"):
        simulate_drive(tmp_path / "a", frames=0, preset="tiny")
    with pytest.raises(ConfigurationError, match="unknown preset 'huge'"):
        simulate_drive(tmp_path / "a", frames=1, preset="huge")
    with pytest.raises(ConfigurationError, match="unknown day 'snow'"):
        simulate_drive(tmp_path / "a", frames=1, preset="tiny", day="snow")
    with pytest.raises(InputError, match="frame_interval_s"):
        simulate_drive(tmp_path / "a", frames=1, preset="tiny", frame_interval_s=0.0)
    with pytest.raises(InputError, match="bag_name"):
        simulate_drive(tmp_path / "a", frames=1, preset="tiny", bag_name="a/b")
    night = int(sun.DAYS["clear"].time_ns(2.0))
    with pytest.raises(InputError, match="above the horizon"):
        simulate_drive(tmp_path / "night", frames=1, preset="tiny", start_time=night, show_progress=False)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(InputError, match="not empty"):
        simulate_drive(tmp_path / "full", frames=1, preset="tiny")
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="not a folder"):
        simulate_drive(tmp_path / "file", frames=1, preset="tiny")


def test_cli_drive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = run(["simulate", "drive", str(tmp_path / "d"), "--frames", "1", "--preset", "tiny", "--seed", "2"])
    assert code == 0
    assert "wrote 1 drive frames (tiny, seed 2)" in capsys.readouterr().out
    assert (tmp_path / "d" / "VNIR_RAW" / "sim_drive_0000.npy").is_file()
    assert run(["simulate", "drive", str(tmp_path / "d"), "--frames", "1", "--preset", "tiny"]) == 2
    assert "not empty" in capsys.readouterr().err

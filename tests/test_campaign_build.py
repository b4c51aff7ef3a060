"""Campaign stores built from (simulated) recordings: QC, provenance, append, kill-safety, CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hyperdrive.cli import run
from hyperdrive.errors import CampaignError, ConfigurationError
from hyperdrive.io.campaign import open_campaign
from hyperdrive.io.campaign_build import BuildReport, build_campaign
from hyperdrive.io.campaign_qc import (
    REASONS,
    QCThresholds,
    block_shape,
    is_capped_cube,
    ratio_outliers,
    shape_deviation,
)
from hyperdrive.io.campaign_sources import SourceError
from hyperdrive.io.campaign_store import sample_key, store_samples
from hyperdrive.io.campaign_tools import campaign_info, merge_campaigns
from hyperdrive.io.messages import cube_message, spectrum_message
from hyperdrive.io.rosbag import BagReader, BagWriter
from hyperdrive.sensors.camera import load_camera
from hyperdrive.simulation.campaign import simulate_campaign
from hyperdrive.simulation.campaign_recording import simulate_campaign_recording

# simulated data (solar spectra from pvlib): skipped with the reason without the [sim] extra
pytestmark = pytest.mark.extra("sim")

#: required precision and recall of the fault detection
MIN_PRECISION = MIN_RECALL = 0.95
#: share of a dark recording's captures the capped-frame rule must recognise when given as a main source
MIN_RECOGNISED_DARKS = 0.8
#: held-out MSE of a model trained on the built store, relative to the direct store's model
MSE_RATIO_TOLERANCE = 0.10
DAYS = ("clear", "hazy", "wet")
#: (format, camera, build binning, camera integration time for sources that lack it [ms])
FORMATS = {
    "ros1": ("vnir", 1, 0.5),
    "ros2": ("vnir", 1, 0.5),
    "ros2-mcap": ("vnir", 1, 0.5),
    "dataset": ("vnir", 1, None),
    "raw": ("swir", 8, None),
}


def _day_paths(root: Path, fmt: str) -> list[Path]:
    return [root / (f"{d}.bag" if fmt == "ros1" else d) for d in DAYS]


def _dark_path(root: Path, fmt: str) -> Path:
    return root / ("darks.bag" if fmt == "ros1" else "darks")


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("recordings")
    return {
        fmt: simulate_campaign_recording(base / fmt, camera=cam, format=fmt, preset="tiny")
        for fmt, (cam, _, _) in FORMATS.items()
    }


def _build(rec: Path, fmt: str, out: Path, **kw: Any) -> BuildReport:
    cam, binning, t_ms = FORMATS[fmt]
    kw.setdefault("dark_sources", [_dark_path(rec, fmt)])
    return build_campaign(
        kw.pop("sources", _day_paths(rec, fmt)),
        camera=cam,
        out=out,
        binning=binning,
        camera_integration_time_ms=t_ms,
        **kw,
    )


def _killed_build(tmp_path: Path, *args: str) -> None:
    """Run ``hyperdrive campaign build ARGS`` in a subprocess and SIGKILL it once its staging file exists."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    cmd = [sys.executable, "-m", "hyperdrive", "campaign", "build", *args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None and not any(tmp_path.glob(".c.zarr.build-*/staging.u16")):
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


@pytest.fixture(scope="module")
def built(recordings: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, BuildReport]]:
    base = tmp_path_factory.mktemp("built")
    return {fmt: (base / f"{fmt}.zarr", _build(rec, fmt, base / f"{fmt}.zarr")) for fmt, rec in recordings.items()}


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_build_rejects_injected_faults_with_the_right_reason(
    fmt: str, recordings: dict[str, Path], built: dict[str, tuple[Path, BuildReport]]
) -> None:
    truth = json.loads((recordings[fmt] / "truth.json").read_text())
    want = {f["key"]: f["reason"] for f in truth["faults"]}
    _, rep = built[fmt]
    got = {sample_key(r.source, r.entry, r.message_time_ns): r.reason for r in rep.rejections}
    right = sum(1 for k, reason in got.items() if want.get(k) == reason)
    assert right / len(got) >= MIN_PRECISION, {k: v for k, v in got.items() if want.get(k) != v}
    assert right / len(want) >= MIN_RECALL, {k: v for k, v in want.items() if got.get(k) != v}
    assert set(truth["faults"][0]) == {"key", "fault", "reason"}
    assert rep.n_samples == truth["n_good"]
    assert rep.counts["unreadable"] >= 1  # the truncated message did not stop the build


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_built_store_equals_the_direct_simulation(
    fmt: str, built: dict[str, tuple[Path, BuildReport]], tmp_path: Path
) -> None:
    cam = FORMATS[fmt][0]
    direct = open_campaign(simulate_campaign(tmp_path / "direct.zarr", camera=cam, preset="tiny", show_progress=False))
    store = open_campaign(built[fmt][0])
    a, b = direct.dataset, store.dataset
    np.testing.assert_array_equal(b["camera_counts"].values, a["camera_counts"].values)
    np.testing.assert_array_equal(b["spectrometer_counts"].values, a["spectrometer_counts"].values)
    np.testing.assert_array_equal(store.time_ns, direct.time_ns)
    np.testing.assert_array_equal(b["camera_dark_counts"].values, a["camera_dark_counts"].values)
    np.testing.assert_array_equal(b["camera_integration_time_ms"].values, a["camera_integration_time_ms"].values)


def test_store_keeps_provenance_temperatures_gain_and_dark_metadata(
    built: dict[str, tuple[Path, BuildReport]], tmp_path: Path
) -> None:
    raw = open_campaign(built["raw"][0])
    ds = raw.dataset
    samples = store_samples(raw)
    assert len(set(samples.keys)) == raw.n_samples
    assert {Path(s).name for s in samples.sources} == set(DAYS)
    assert all(e.endswith(".raw") for e in samples.entries)
    np.testing.assert_array_equal(ds["camera_gain"].values, 1.0)  # sidecar 'analog gain'
    assert np.all(np.isfinite(ds["camera_temperature_c"].values))
    assert np.all(np.isfinite(ds["spectrometer_temperature_c"].values))
    direct = simulate_campaign(tmp_path / "direct.zarr", camera="swir", preset="tiny", show_progress=False)
    np.testing.assert_array_equal(
        ds["camera_dark_integration_time_ms"].values,
        open_campaign(direct).dataset["camera_dark_integration_time_ms"].values,
    )
    assert np.all(np.isfinite(ds["camera_dark_temperature_c"].values))
    bag = open_campaign(built["ros1"][0])
    entries = set(store_samples(bag).entries)
    assert entries == {"/ximea/cube"}
    assert np.all(np.isnan(bag.dataset["camera_gain"].values))  # DataCube does not record it
    assert np.all(np.abs(bag.dataset["spectrometer_time_ns"].values - bag.time_ns) <= 1_000_000_000)


def test_bags_hold_both_datacube_definitions(recordings: dict[str, Path]) -> None:
    types = {}
    for fmt, name in (("ros1", "clear.bag"), ("ros2", "clear")):
        with BagReader(recordings[fmt] / name) as bag:
            fields = dict(bag.reader.typestore.fielddefs["hyper_drive/msg/DataCube"][1])
            types[fmt] = fields["data"][1][0][1][0]
    assert types == {"ros1": "int16", "ros2": "float32"}


def test_darks_are_recognised_in_the_main_sources(recordings: dict[str, Path], tmp_path: Path) -> None:
    rec = recordings["ros1"]
    rep = _build(
        rec, "ros1", tmp_path / "c.zarr", sources=[*_day_paths(rec, "ros1"), _dark_path(rec, "ros1")], dark_sources=[]
    )
    hows = [d["how"] for d in rep.darks]
    truth = json.loads((rec / "truth.json").read_text())
    n_dark = truth["darks"]["n_camera"] + truth["darks"]["n_spectrometer"]
    assert len(hows) >= MIN_RECOGNISED_DARKS * n_dark
    assert all(h.startswith("recognised") for h in hows)
    assert {Path(d["source"]).name for d in rep.darks} == {"darks.bag"}
    assert rep.n_samples == truth["n_good"]  # captures not recognised as darks are rejected, not kept


def test_append_and_rebuild_add_nothing_twice(
    recordings: dict[str, Path], built: dict[str, tuple[Path, BuildReport]], tmp_path: Path
) -> None:
    rec, out = recordings["dataset"], tmp_path / "c.zarr"
    days = _day_paths(rec, "dataset")
    first = _build(rec, "dataset", out, sources=days[:2])
    second = _build(rec, "dataset", out, sources=days[1:], append=True)
    assert second.n_existing == first.n_samples
    assert second.n_already_in == first.n_samples - _n_day(first, "clear")  # the hazy samples
    full = open_campaign(built["dataset"][0])
    store = open_campaign(out)
    np.testing.assert_array_equal(store.time_ns, full.time_ns)
    np.testing.assert_array_equal(store.dataset["camera_counts"].values, full.dataset["camera_counts"].values)
    again = _build(rec, "dataset", out, sources=[*days, days[0]], append=True)
    assert again.n_added == 0
    assert open_campaign(out).n_samples == full.n_samples
    assert store.dataset["camera_dark_counts"].shape[0] == full.dataset["camera_dark_counts"].shape[0]
    with pytest.raises(CampaignError, match="already exists; pass append=True"):
        _build(rec, "dataset", out)


def _n_day(rep: BuildReport, day: str) -> int:
    c = open_campaign(rep.out)
    return sum(1 for s in store_samples(c).sources if Path(s).name == day)


def test_sigkill_during_append_leaves_a_valid_store_and_rerun_completes(
    recordings: dict[str, Path], built: dict[str, tuple[Path, BuildReport]], tmp_path: Path
) -> None:
    rec, out = recordings["ros1"], tmp_path / "c.zarr"
    days = _day_paths(rec, "ros1")
    first = _build(rec, "ros1", out, sources=days[:1])
    _killed_build(tmp_path, *map(str, days[1:]), "--camera", "vnir", "--out", str(out), "--append",
                  "--camera-integration-time-ms", "0.5", "--dark", str(_dark_path(rec, "ros1")))  # fmt: skip
    mid = open_campaign(out)
    assert mid.n_samples in (first.n_samples, built["ros1"][1].n_samples)
    assert len(set(store_samples(mid).keys)) == mid.n_samples
    _build(rec, "ros1", out, sources=days[1:], append=True)
    full, store = open_campaign(built["ros1"][0]), open_campaign(out)
    np.testing.assert_array_equal(store.time_ns, full.time_ns)
    np.testing.assert_array_equal(store.dataset["camera_counts"].values, full.dataset["camera_counts"].values)
    assert not list(tmp_path.glob(".c.zarr.*"))


def test_merge_equals_one_build_and_info_reports(
    recordings: dict[str, Path], built: dict[str, tuple[Path, BuildReport]], tmp_path: Path
) -> None:
    rec = recordings["ros2"]
    days = _day_paths(rec, "ros2")
    rep_a = _build(rec, "ros2", tmp_path / "a.zarr", sources=days[:1])
    rep_b = _build(rec, "ros2", tmp_path / "b.zarr", sources=days)
    merged = merge_campaigns(tmp_path / "a.zarr", tmp_path / "b.zarr", tmp_path / "m.zarr")
    full = open_campaign(built["ros2"][0])
    np.testing.assert_array_equal(merged.time_ns, full.time_ns)
    np.testing.assert_array_equal(merged.dataset["camera_counts"].values, full.dataset["camera_counts"].values)
    info = campaign_info(tmp_path / "m.zarr")
    assert sum(info["samples_per_day"].values()) == full.n_samples == sum(info["samples_per_hour"].values())
    assert sum(sum(h.values()) for h in info["samples_per_day_hour"].values()) == full.n_samples
    assert info["darks"]["camera"]["n"] == full.dataset.sizes["camera_dark_sample"]
    assert info["rejection_counts"] == {k: rep_a.counts[k] + rep_b.counts[k] for k in rep_a.counts}
    with pytest.raises(CampaignError, match="cameras differ"):
        merge_campaigns(tmp_path / "a.zarr", built["raw"][0], tmp_path / "x.zarr")


def test_cli_info_plot_and_build(
    recordings: dict[str, Path],
    built: dict[str, tuple[Path, BuildReport]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert run(["campaign", "info", str(built["raw"][0]), "--plot", str(tmp_path / "cov.png")]) == 0
    out = capsys.readouterr().out
    assert "samples per day" in out
    assert "rejected at build: unreadable 2" in out
    assert (tmp_path / "cov.png").read_bytes()[:4] == b"\x89PNG"
    rec = recordings["dataset"]
    code = run(
        [
            "campaign",
            "build",
            *map(str, _day_paths(rec, "dataset")),
            "--camera",
            "vnir",
            "--out",
            str(tmp_path / "c.zarr"),
            "--dark",
            str(_dark_path(rec, "dataset")),
            "--report",
            str(tmp_path / "r.json"),
        ]
    )
    assert code == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["n_samples"] == 60
    assert report["rejection_counts"]["panel_shape"] == 4


def _one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str], match: str) -> None:
    assert run(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert match in err, err


def test_bad_inputs_give_one_line_and_exit_2(
    recordings: dict[str, Path],
    built: dict[str, tuple[Path, BuildReport]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    (tmp_path / "empty").mkdir()
    base = ["--camera", "vnir", "--out", str(tmp_path / "c.zarr"), "--camera-integration-time-ms", "0.5"]
    _one_line_exit_2(["campaign", "build", str(tmp_path / "empty"), *base], capsys, "empty folder")
    # a bag without camera or spectrometer topics
    odd = tmp_path / "odd.bag"
    with BagWriter(odd, format="ros1") as w:
        w.write("/tf", w.store.types["std_msgs/msg/String"](data="x"), 1)
    _one_line_exit_2(["campaign", "build", str(odd), *base], capsys, "holds no")
    # cubes without any spectrometer reading in range
    far = tmp_path / "far.bag"
    cube = np.full((26, 50, 24), 300.0, np.float32)
    wl = load_camera("vnir").wavelength_nm
    with BagWriter(far, format="ros1") as w:
        for k in range(3):
            t = 10**18 + k * 10**11
            w.write("/ximea/cube", cube_message(cube + k, timestamp_ns=t, wavelength_nm=wl, flavour="ros1"), t)
            s = np.linspace(1000, 30000, 256)
            w.write(
                "/ibsen_vnir/spectral_data",
                spectrum_message(
                    s, timestamp_ns=t + 5 * 10**9, wavelength_nm=np.zeros(0), integration_time_ms=0.5, flavour="ros1"
                ),
                t + 5 * 10**9,
            )
    rec = recordings["ros1"]
    _one_line_exit_2(
        ["campaign", "build", str(far), *base, "--dark", str(_dark_path(rec, "ros1"))], capsys, "check the clocks"
    )
    # cubes but no spectrometer topic
    nospec = tmp_path / "nospec.bag"
    with BagWriter(nospec, format="ros1") as w:
        w.write("/ximea/cube", cube_message(cube, timestamp_ns=10**18, wavelength_nm=wl, flavour="ros1"), 10**18)
    _one_line_exit_2(
        ["campaign", "build", str(nospec), *base, "--dark", str(_dark_path(rec, "ros1"))],
        capsys,
        "no vis-nir spectrometer readings",
    )
    # other camera's store with --append
    swir_store = built["raw"][0]
    _one_line_exit_2(
        [
            "campaign",
            "build",
            str(_day_paths(rec, "ros1")[0]),
            "--camera",
            "vnir",
            "--out",
            str(swir_store),
            "--append",
            "--camera-integration-time-ms",
            "0.5",
            "--dark",
            str(_dark_path(rec, "ros1")),
        ],
        capsys,
        "is a swir campaign",
    )
    # bags do not record the camera exposure
    _one_line_exit_2(
        ["campaign", "build", str(_day_paths(rec, "ros1")[0]), "--camera", "vnir", "--out", str(tmp_path / "d.zarr")],
        capsys,
        "--camera-integration-time-ms",
    )
    # no darks anywhere
    _one_line_exit_2(["campaign", "build", str(_day_paths(rec, "ros1")[0]), *base], capsys, "no camera dark captures")
    assert not (tmp_path / "c.zarr").exists()


@pytest.mark.parametrize("method", ["mlr", "lowrank"])
def test_model_on_built_store_matches_direct_store(
    built: dict[str, tuple[Path, BuildReport]], tmp_path: Path, method: str
) -> None:
    from hyperdrive.calibration.evaluate import evaluate_white_model
    from hyperdrive.calibration.models import train_white_model

    direct = simulate_campaign(tmp_path / "direct.zarr", camera="vnir", preset="tiny", show_progress=False)
    held_out = open_campaign(
        simulate_campaign(tmp_path / "held.zarr", camera="vnir", preset="tiny", seed=1, show_progress=False)
    )
    mse = {}
    for name, path in (("built", built["dataset"][0]), ("direct", direct)):
        model = train_white_model(path, method, show_progress=False)
        mse[name] = evaluate_white_model(model, held_out, subset="all").noisy.mse
    assert abs(mse["built"] - mse["direct"]) <= MSE_RATIO_TOLERANCE * mse["direct"]


def test_capped_frame_rule_and_shape_and_ratio_checks(rng: np.random.Generator) -> None:
    q = QCThresholds()
    rows, cols = np.mgrid[:30, :40]
    vignetting = 1.0 - 0.3 * (((rows - 15) / 15) ** 2 + ((cols - 20) / 20) ** 2)
    white = (40 + 500 * vignetting)[:, :, None] * np.ones(24) + rng.normal(0, 2, (30, 40, 24))
    dark = 6 + rng.normal(0, 2, (30, 40, 24))
    dim_white = (6 + 35 * vignetting)[:, :, None] * np.ones(24)
    assert is_capped_cube(dark, 1023, q)[0]
    assert not is_capped_cube(white, 1023, q)[0]
    assert not is_capped_cube(dim_white, 1023, q)[0]  # dim but structured: a white at dawn
    shapes = np.stack(
        [block_shape(white * s) for s in (0.5, 1.0, 1.5)]
        + [block_shape(np.where(rows[:, :, None] < 10, 0.3, 1) * white)]
    )
    dev = shape_deviation(shapes)
    assert np.all(dev[:3] < q.shape_tolerance)
    assert dev[3] > q.shape_tolerance
    t = np.arange(12) * 300 * 10**9
    r = 0.01 * np.arange(12)
    r[6] += 1.0
    d = ratio_outliers(t, r, tolerance=q.ratio_tolerance)
    assert np.argmax(d) == 6
    assert d[6] > q.ratio_tolerance
    assert np.all(np.delete(d, 6) < q.ratio_tolerance)


def test_source_kinds_are_checked(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no such source"):
        build_campaign([tmp_path / "missing"], camera="vnir", out=tmp_path / "c.zarr")
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(SourceError, match="not a campaign source"):
        build_campaign([tmp_path / "x.txt"], camera="vnir", out=tmp_path / "c.zarr")


def test_sigkill_during_a_first_build_leaves_no_store_or_a_whole_one(
    recordings: dict[str, Path], tmp_path: Path
) -> None:
    rec, out = recordings["dataset"], tmp_path / "c.zarr"
    _killed_build(tmp_path, *map(str, _day_paths(rec, "dataset")), "--camera", "vnir", "--out", str(out),
                  "--dark", str(_dark_path(rec, "dataset")))  # fmt: skip
    if out.exists():
        assert open_campaign(out).n_samples == 60
    rep = _build(rec, "dataset", out, append=out.exists())
    assert open_campaign(out).n_samples == 60
    assert rep.n_samples == 60
    assert not list(tmp_path.glob(".c.zarr.*"))


def test_min_interval_keeps_one_sample_per_interval(recordings: dict[str, Path], tmp_path: Path) -> None:
    rec = recordings["dataset"]
    rep = _build(rec, "dataset", tmp_path / "c.zarr", min_interval_s=2 * 3600.0)
    t = open_campaign(tmp_path / "c.zarr").time_ns
    gaps = np.diff(t)
    assert np.all(gaps >= 2 * 3600 * 10**9)
    assert rep.ignored["closer_than_min_interval"] == 60 - rep.n_samples


def test_dim_reading_synchronized_with_a_white_frame_is_a_sample_not_a_dark(
    recordings: dict[str, Path], tmp_path: Path
) -> None:
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(recordings["dataset"], rec)
    sources = [*_day_paths(rec, "dataset"), _dark_path(rec, "dataset")]  # darks recognised, not given
    base = _build(rec, "dataset", tmp_path / "base.zarr", sources=sources, dark_sources=[])
    spectra = rec / "clear" / "SOLAR_SPECTRA"
    name = sorted(spectra.iterdir())[10]
    dark = np.load(sorted((rec / "darks" / "SOLAR_SPECTRA").iterdir())[0])
    reading = np.load(name)
    np.save(name, (dark + 0.005 * (reading - dark)).astype(np.float32))  # capped-looking, but a sample
    rep = _build(rec, "dataset", tmp_path / "c.zarr", sources=sources, dark_sources=[])

    def n_spec(r: BuildReport) -> int:
        return len([d for d in r.darks if d["kind"] == "spectrometer"])

    assert n_spec(rep) == n_spec(base)
    cam_file = f"VNIR_RAW/{name.name}"
    assert [r.reason for r in rep.rejections if r.entry == cam_file] == ["illumination_changed"]


def test_raw_folder_spectrometer_tables_report_bad_rows(recordings: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(recordings["raw"], rec)
    csv_path = rec / "clear" / "spectra.csv"
    lines = csv_path.read_text().splitlines()
    lines.append("not-a-time,1,,nir," + ",".join(["1"] * 128))
    csv_path.write_text("\n".join(lines) + "\n")
    (rec / "hazy" / "extra.npy").write_bytes(b"\x93NUMPY garbage")
    rep = _build(rec, "raw", tmp_path / "c.zarr")
    reasons = {r.entry: r.detail for r in rep.rejections if r.reason == "unreadable"}
    assert any(e.startswith("spectra.csv:") and "bad spectrometer row" in d for e, d in reasons.items())
    assert any(e == "extra.npy" and "cannot read spectrometer table" in d for e, d in reasons.items())
    assert rep.n_samples == 60


def test_small_append_judges_the_panel_shape_against_the_store(recordings: dict[str, Path], tmp_path: Path) -> None:
    import shutil

    rec = recordings["dataset"]
    truth = json.loads((rec / "truth.json").read_text())
    fault = next(f for f in truth["faults"] if f["fault"] == "shadow" and not f["key"].startswith("clear|"))
    day, entry, _ = fault["key"].split("|")
    shadow = Path(entry).stem
    good = f"{day}_{int(shadow.rsplit('_', 1)[1]) - 1:04d}"  # the regular sample it follows
    mini = tmp_path / f"{day}_mini"
    for sub, suffix in (("VNIR_RAW", ".npy"), ("SOLAR_SPECTRA", ".npy"), ("METADATA", ".json")):
        (mini / sub).mkdir(parents=True)
        for stem in (shadow, good):
            shutil.copy(rec / day / sub / f"{stem}{suffix}", mini / sub / f"{stem}{suffix}")
    out = tmp_path / "c.zarr"
    first = _build(rec, "dataset", out, sources=[rec / "clear"])
    rep = _build(rec, "dataset", out, sources=[mini], append=True)
    assert [r.reason for r in rep.rejections] == ["panel_shape"]
    assert rep.rejections[0].entry == entry
    assert rep.n_samples == first.n_samples + 1


def test_info_and_merge_accept_simulated_stores(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = simulate_campaign(tmp_path / "a.zarr", camera="swir", preset="tiny", show_progress=False)
    b = simulate_campaign(tmp_path / "b.zarr", camera="swir", preset="tiny", seed=1, show_progress=False)
    assert run(["campaign", "info", str(a), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["n_samples"] == 60
    assert info["camera_temperature_c"] is not None  # from the simulation truth
    assert run(["campaign", "merge", str(a), str(b), "--out", str(tmp_path / "m.zarr")]) == 0
    merged = open_campaign(tmp_path / "m.zarr")
    assert merged.n_samples == 120
    assert np.all(np.diff(merged.time_ns) >= 0)
    n_darks = [open_campaign(p).dataset.sizes["camera_dark_sample"] for p in (a, b)]
    assert merged.dataset.sizes["camera_dark_sample"] == sum(n_darks)
    assert run(["campaign", "merge", str(a), str(a), "--out", str(tmp_path / "m2.zarr")]) == 0
    assert open_campaign(tmp_path / "m2.zarr").n_samples == 60  # same provenance: nothing twice


def test_cli_simulate_campaign_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rec"
    assert run(["simulate", "campaign-recording", str(out), "--camera", "swir", "--format", "dataset"]) == 0
    assert "60 good samples, 14 faulty frames" in capsys.readouterr().out
    truth = json.loads((out / "truth.json").read_text())
    assert {f["reason"] for f in truth["faults"]} == set(REASONS)
    assert sorted(p.name for p in out.iterdir()) == ["clear", "darks", "hazy", "truth.json", "wet"]
    _one_line_exit_2(
        ["simulate", "campaign-recording", str(tmp_path / "x"), "--format", "hdf5"], capsys, "unknown recording format"
    )
    _one_line_exit_2(["simulate", "campaign-recording", str(out)], capsys, "already exists")


SYSTEM_PYTHON = Path("/usr/bin/python3")


def _has_real_rosbag() -> bool:
    if not SYSTEM_PYTHON.is_file():
        return False
    probe = subprocess.run([str(SYSTEM_PYTHON), "-c", "import rosbag, genpy.dynamic"], capture_output=True)
    return probe.returncode == 0


@pytest.mark.skipif(not _has_real_rosbag(), reason="Debian python3-rosbag and python3-genpy are not installed")
def test_bags_written_by_the_real_ros1_library_with_int16_cubes_build(
    recordings: dict[str, Path], built: dict[str, tuple[Path, BuildReport]], tmp_path: Path
) -> None:
    script = Path(__file__).with_name("rosbag_real_rewrite.py")
    real = []
    for src in _day_paths(recordings["ros1"], "ros1"):
        dst = tmp_path / src.name
        done = subprocess.run([str(SYSTEM_PYTHON), str(script), str(src), str(dst)], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert int(done.stdout.strip()) > 0
        real.append(dst)
    with BagReader(real[0]) as bag:  # the int16 definition is what the bag now stores
        defs = [c.msgdef for c in bag.reader.connections if c.msgtype.endswith("DataCube")]
    assert defs
    assert all("int16[] data" in str(d) for d in defs)
    report = _build(recordings["ros1"], "ros1", tmp_path / "real.zarr", sources=real)
    direct_path, direct_report = built["ros1"]
    assert report.n_samples == direct_report.n_samples > 0
    got, want = open_campaign(tmp_path / "real.zarr"), open_campaign(direct_path)
    # the same frames as the rosbags-written bags, rounded to whole counts by the int16 variant
    np.testing.assert_array_equal(got.load_small("camera_counts"), want.load_small("camera_counts"))
    np.testing.assert_array_equal(got.time_ns, want.time_ns)


def test_staged_candidates_do_not_keep_their_cubes(
    recordings: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Memory of a build must not grow with the samples: a staged cube is read back from the staging file."""
    import hyperdrive.io.campaign_build as cb

    made: list[Any] = []

    class Recorded(cb.Candidate):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(cb, "Candidate", Recorded)
    fmt = next(iter(FORMATS))
    rep = _build(recordings[fmt], fmt, tmp_path / "c.zarr")
    assert rep.n_samples > 0
    assert len(made) >= rep.n_samples
    assert all(c.rec.cube.size == 0 for c in made)


def test_site_and_panel_geometry_recorded_for_training(recordings: dict[str, Path], tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """A lab's build records where it was and how much sky the head hid from the panel; training then fits
    the tile correction and the whole-sky factors from them."""
    from hyperdrive.calibration.models import train_white_model

    rec = recordings["dataset"]
    out = tmp_path / "site.zarr"
    _build(rec, "dataset", out, site=(42.36, -71.06, 12.0), panel_sky_view=0.975)
    attrs = open_campaign(out).dataset.attrs
    assert (attrs["site_latitude_deg"], attrs["site_longitude_deg"], attrs["site_altitude_m"]) == (42.36, -71.06, 12.0)
    assert attrs["camera_target_sky_view"] == 0.975
    model = train_white_model(out, "mlr", show_progress=False, augment=False)
    assert model.preprocessing.tile_correction is not None
    assert model.config["panel_sky_view"] == 0.975
    plain = tmp_path / "plain.zarr"
    _build(rec, "dataset", plain)
    bare = train_white_model(plain, "mlr", show_progress=False, augment=False)
    assert bare.preprocessing.tile_correction is None
    assert bare.config["panel_sky_view"] is None
    with pytest.raises(ConfigurationError, match="latitude"):
        _build(rec, "dataset", tmp_path / "x.zarr", site=(95.0, 0.0))
    with pytest.raises(ConfigurationError, match="panel sky view"):
        _build(rec, "dataset", tmp_path / "y.zarr", panel_sky_view=0.2)
    base = ["campaign", "build", str(rec), "--camera", "vnir", "--out", str(tmp_path / "z.zarr")]
    _one_line_exit_2([*base, "--site-latitude", "42"], capsys, "--site-longitude")
    _one_line_exit_2([*base, "--panel-sky-view", "3"], capsys, "panel sky view")

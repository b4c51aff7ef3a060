"""A SIGKILL of any command that writes through temporaries, then a rerun, leaves exactly the outputs of an
uninterrupted run and nothing else (``calibrate`` itself: tests/test_pipeline_resume.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from hyperdrive._util import TEMP_MARK, atomic_path, remove_stale_temps, sweep_stale_temps, temp_prefix
from hyperdrive.calibration.models import load_white_model
from hyperdrive.cli import run
from hyperdrive.io.rawframe import header_for, write_raw_frame
from hyperdrive.sensors.camera import load_camera

SRC = Path(__file__).resolve().parents[1] / "src"

# killed just before the n-th os.replace / os.rename into the output folder (the moment a finished temporary is
# published there; renames elsewhere, e.g. numba writing its cache on a first run, do not count)
_CHILD = textwrap.dedent(
    """
    import os, signal, sys
    sys.path.insert(0, {src!r})
    n, out = int(sys.argv[1]), os.path.realpath(sys.argv[2])
    calls = 0

    def killing(original):
        def wrapper(*args, **kwargs):
            global calls
            if os.path.realpath(os.fspath(args[1])).startswith(out + os.sep):
                calls += 1
                if calls == n:
                    os.kill(os.getpid(), signal.SIGKILL)
            return original(*args, **kwargs)
        return wrapper

    os.replace = killing(os.replace)
    os.rename = killing(os.rename)
    from hyperdrive.cli import run
    sys.exit(run(sys.argv[3:]))
    """
)


def _timeless(node: object) -> object:
    """A model file's metadata less its measured durations (``metrics/*_seconds``), which differ run to run."""
    if isinstance(node, dict):
        return {k: _timeless(v) for k, v in node.items() if not k.endswith("_seconds")}
    if isinstance(node, list):
        return [_timeless(v) for v in node]
    return node


def _npz(path: Path) -> dict[str, object]:
    with np.load(path, allow_pickle=False) as z:
        arrays: dict[str, object] = {k: z[k].tobytes() for k in z.files}
    if "checksum" in arrays:  # a model file: it must verify; its checksum covers the durations, so compare without
        load_white_model(path)
        del arrays["checksum"]
        arrays["metadata"] = _timeless(json.loads(bytes(arrays["metadata"]).decode()))  # type: ignore[arg-type]
    return arrays


def _contents(root: Path) -> dict[str, object]:
    """Every file under ``root``: bytes, or for ``.npz`` the arrays (zip members carry their write time)."""
    out: dict[str, object] = {}
    for p in sorted(root.rglob("*")):
        if p.is_dir():
            out[str(p.relative_to(root))] = "dir"
        elif p.suffix == ".npz":
            out[str(p.relative_to(root))] = _npz(p)
        elif p.name in ("zarr.json", ".zmetadata"):  # the same metadata; older zarr lists it in listing order
            out[str(p.relative_to(root))] = json.loads(p.read_text())
        else:
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from conftest import missing_extra_reason

    reason = missing_extra_reason("sim")  # the inputs are simulated
    if reason is not None:
        pytest.skip(reason)
    from hyperdrive.calibration.models import train_white_model
    from hyperdrive.io.npzio import CubeRecord, save_cube_npz
    from hyperdrive.simulation.drive import simulate_drive
    from test_pipeline_distributed import _campaign

    root = tmp_path_factory.mktemp("inputs")
    cam = load_camera("swir")
    frame = np.random.default_rng(0).uniform(0, 7000, (cam.sensor_rows, cam.sensor_cols)).astype(np.float32)
    raw, _ = write_raw_frame(
        root / "f", frame, header_for(frame, integration_time_ms=1.0, timestamp_ns=1, saturation_value=7100)
    )
    store = _campaign(root / "c.zarr", np.random.default_rng(1), n=5)
    model = train_white_model(store, "mlr", split="none", augment=False, show_progress=False).save(root / "m.npz")
    # a calibrated run to register: the tiny drive's counts cubes stand in for its reflectance cubes
    drive = simulate_drive(root / "drive", frames=2, preset="tiny", show_progress=False)
    for cam in ("vnir", "swir"):
        for cube in sorted((drive / f"{cam.upper()}_RAW").glob("*.npy")):
            record = CubeRecord(np.load(cube), load_camera(cam).wavelength_nm, units="reflectance")
            save_cube_npz(root / "run" / f"{cam.upper()}_REFLECTANCE" / f"{cube.stem}.npz", record)
    return {"raw": raw, "store": store, "model": model, "run": root / "run"}


COMMANDS = {
    "demosaic npz": lambda i, out: ["demosaic", str(i["raw"]), "--camera", "swir", "--out", str(out / "c.npz")],
    "demosaic envi": lambda i, out: ["demosaic", str(i["raw"]), "--camera", "swir", "--out", str(out / "c.hdr")],
    "train": lambda i, out: ["train", str(i["store"]), "--method", "mlr", "--out", str(out / "m.npz")],
    "calibrate-distributed": lambda i, out: ["calibrate-distributed", str(i["model"]), str(i["store"]), "--out", str(out)],
    "simulate campaign": lambda i, out: ["simulate", "campaign", str(out / "s.zarr"), "--camera", "swir", "--preset", "tiny"],
    "simulate drive": lambda i, out: ["simulate", "drive", str(out / "d"), "--frames", "2", "--preset", "tiny"],
    "register": lambda i, out: ["register", str(i["run"]), "--binning", "8", "--out", str(out / "reg")],
}  # fmt: skip


@pytest.mark.parametrize(
    ("command", "n"),
    [("demosaic npz", 1), ("demosaic envi", 1), ("demosaic envi", 2), ("train", 1),
     pytest.param("calibrate-distributed", 1, marks=pytest.mark.extra("dask")), ("simulate campaign", 1), ("simulate drive", 1), ("simulate drive", 9),
     ("register", 1), ("register", 3)],
)  # fmt: skip
def test_sigkill_then_rerun_leaves_exactly_the_uninterrupted_outputs(
    tmp_path: Path, inputs: dict[str, Path], command: str, n: int
) -> None:
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    ref.mkdir()
    killed.mkdir()
    assert run(COMMANDS[command](inputs, ref)) == 0
    child = tmp_path / "child.py"
    child.write_text(_CHILD.format(src=str(SRC)))
    env = {**os.environ, "HYPERDRIVE_NO_PROGRESS": "1", "PYTHONPATH": str(SRC)}
    argv = [sys.executable, str(child), str(n), str(killed), *COMMANDS[command](inputs, killed)]
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == -signal.SIGKILL, done.stderr
    assert list(killed.rglob(f"*{TEMP_MARK}*"))  # the kill left a temporary file or staging folder
    assert run(COMMANDS[command](inputs, killed)) == 0
    assert not list(killed.rglob(f"*{TEMP_MARK}*"))
    assert _contents(killed) == _contents(ref)


def test_sweep_removes_only_dead_processes_temporaries_once_per_folder(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    time.sleep(0.05)
    stale = tmp_path / f".out.npz.{pid}.abc{TEMP_MARK}.npz"
    stale.write_bytes(b"x")
    mine = tmp_path / f"{temp_prefix('other.npz')}xyz{TEMP_MARK}.npz"
    mine.write_bytes(b"y")
    with atomic_path(tmp_path / "out.npz") as tmp:
        tmp.write_bytes(b"z")
    assert not stale.exists()  # a dead process's leftover, removed by the first write into the folder
    assert mine.exists()  # a live process's temporary stays
    stale.write_bytes(b"x")
    assert sweep_stale_temps(tmp_path) == []  # once per process and folder
    assert remove_stale_temps(tmp_path) == [stale]


def test_only_an_unfinished_simulation_folder_is_emptied_for_the_rerun(tmp_path: Path) -> None:
    """A recorded dataset (no ``TRUTH/materials.json``) or a folder with other files is never emptied."""
    from hyperdrive.errors import InputError
    from hyperdrive.simulation.dataset_writer import prepare_output

    recorded = tmp_path / "recorded"
    (recorded / "VNIR_RAW").mkdir(parents=True)
    (recorded / "VNIR_RAW" / "a_0.npy").write_bytes(b"data")
    with pytest.raises(InputError, match="not empty"):
        prepare_output(recorded, overwrite=False)
    assert (recorded / "VNIR_RAW" / "a_0.npy").read_bytes() == b"data"
    mixed = tmp_path / "mixed"
    (mixed / "TRUTH").mkdir(parents=True)
    (mixed / "TRUTH" / "materials.json").write_text("{}")
    (mixed / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not empty"):
        prepare_output(mixed, overwrite=False)
    assert (mixed / "notes.txt").read_text() == "mine"
    unfinished = tmp_path / "unfinished"
    (unfinished / "VNIR_RAW").mkdir(parents=True)
    (unfinished / "VNIR_RAW" / "sim_0.npy").write_bytes(b"partial run")
    (unfinished / "TRUTH").mkdir()
    (unfinished / "TRUTH" / "materials.json").write_text("{}")
    prepare_output(unfinished, overwrite=False)
    assert sorted(p.name for p in unfinished.rglob("*")) == ["TRUTH", "materials.json"]


def test_another_hosts_temporaries_are_left_alone(tmp_path: Path) -> None:
    """A folder shared with another machine (or container): its pids mean nothing here, so its temporaries stay."""
    from hyperdrive._util import host_tag

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    time.sleep(0.05)
    other = tmp_path / f".out.npz.other-node-7-{pid}.abc{TEMP_MARK}.npz"
    here = tmp_path / f".out.npz.{host_tag()}-{pid}.abc{TEMP_MARK}.npz"
    legacy = tmp_path / f".out.npz.{pid}.abc{TEMP_MARK}.npz"  # written before temporaries named their host
    for p in (other, here, legacy):
        p.write_bytes(b"x")
    assert temp_prefix("out.npz") == f".out.npz.{host_tag()}-{os.getpid()}."
    assert remove_stale_temps(tmp_path) == sorted([here, legacy])
    assert other.exists()


def test_campaign_build_recovery_leaves_another_hosts_build_alone(tmp_path: Path) -> None:
    from hyperdrive._util import host_tag
    from hyperdrive.io.campaign_store import recover

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    time.sleep(0.05)
    other = tmp_path / f".c.zarr.build-other-node-{pid}"
    mine = tmp_path / f".c.zarr.build-{host_tag()}-{pid}"
    legacy = tmp_path / f".c.zarr.build-{pid}"
    other_old = tmp_path / f".c.zarr.old-other-node-{pid}"  # the other host is between its two renames
    for p in (other, mine, legacy, other_old):
        p.mkdir()
    recover(tmp_path / "c.zarr")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([other.name, other_old.name])

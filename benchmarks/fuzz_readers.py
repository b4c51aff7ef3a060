"""Fuzz every file reader of hyperdrive with mutated inputs built in code.

For each reader a small valid seed (a raw frame + sidecar, a camera XML, a campaign store, an
``.npz`` cube, a dataset folder, ROS 1 / MCAP / sqlite3 bags, an ENVI cube, a white-model file, a
finished ``calibrate`` run to resume from its manifest) is written to a temporary folder, then
mutated: bit flips, truncation, byte insertion, runs of 0x00/0xFF, edits of numbers in text and in
``.npy``/zip headers (huge, negative, NaN, inf, not a number), JSON values of the wrong type,
manifest records pointing elsewhere, and the file replaced by a FIFO, a symlink to ``/dev/zero``, a
dangling or looping symlink, or a folder. Inputs run in a reused worker process
(``fuzz_worker.py``; mutations in ``fuzz_mutations.py``) with a per-input time limit, an
address-space cap and a measured peak (resident high-water mark, or tracemalloc with
``--memory tracemalloc``); an input passes when the reader
returns or raises one of its documented :class:`~hyperdrive.errors.HyperdriveError` subclasses,
within the time limit and the memory bound (``MEMORY_FLOOR`` + the reader's stated bytes per input
byte, e.g. 1100× for formats whose chunks may inflate), and — model file and manifest — when what
it accepted gives the pristine result (else ``silent``). ``tests/test_fuzz_readers.py`` runs a few
hundred inputs in CI; the long run (see docs/explanation/reliability.md) is

    nice -n 10 python benchmarks/fuzz_readers.py --per-reader 10000 --reader all [--seed 0] [--timeout 10]

with ``--chunk 250 --jsonl run.jsonl`` (each reader in turn, 250 inputs at a time, outcomes appended as
each chunk ends, so an interrupted run resumes with ``--start``) and ``--summarize run.jsonl`` to report
what the chunks found. It prints, per reader, the inputs run, accepted, refused (documented
error), and failures by kind (undocumented exception, hang, memory, silent), with the first failures
in full.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # fuzz_worker, fuzz_outputs beside this file

import fuzz_outputs as fo
from fuzz_mutations import _bytes_mutation, _json_mutation, _npz_bomb, mutate  # noqa: F401  (re-exported)
from fuzz_worker import MEMORY_MODES, Outcome, Pool
from hyperdrive.calibration.models.base import Preprocessing
from hyperdrive.errors import CampaignError, HyperdriveError, InputError, ModelFileError, SensorFileError
from hyperdrive.io.campaign import CampaignWriter, open_campaign
from hyperdrive.io.dataset import camera_items, open_dataset
from hyperdrive.io.envi import load_cube_envi, save_cube_envi
from hyperdrive.io.errors import BagError, CubeFileError, DatasetError, FrameError, RawFrameError
from hyperdrive.io.messages import cube_message, spectrum_message, typestore
from hyperdrive.io.npzio import CubeRecord, load_cube_npz, save_cube_npz
from hyperdrive.io.rawframe import header_for, read_raw_frame, write_raw_frame
from hyperdrive.io.rosbag import BAG_FORMATS, BagReader, BagWriter
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.mosaic import demosaic

#: fixed part of the memory bound of every input: interpreter, XML trees, xarray objects [bytes]
MEMORY_FLOOR = 32 << 20
#: ceiling of the bound, whatever the input size (seeds are KiB, so a believed declared size goes far past) [bytes]
MEMORY_BOUND = 256 << 20
T0 = 1_675_897_710_763_760_123


# -- seeds -----------------------------------------------------------------------------------------
def _seed_raw(d: Path, rng: np.random.Generator) -> Path:
    frame = rng.uniform(0, 7000, (8, 10)).astype(np.float32)
    header = header_for(frame, integration_time_ms=5.0, timestamp_ns=T0, saturation_value=7100.0, max_value=8191.0)
    write_raw_frame(d / "frame", frame, header)
    return d / "frame.raw"


def _seed_camera(d: Path, rng: np.random.Generator) -> Path:
    from importlib import resources

    text = resources.files("hyperdrive.data.hyper_drive").joinpath("imec.xml").read_text(encoding="utf-8")
    (d / "imec.xml").write_text(text, encoding="utf-8")
    return d / "imec.xml"


def _seed_campaign(d: Path, rng: np.random.Generator) -> Path:
    rows, cols, bands, pixels = 4, 5, 3, 8
    path = d / "campaign.zarr"
    with CampaignWriter(
        path,
        camera_dark_counts=rng.integers(1, 20, (2, rows, cols, bands)).astype(np.uint16),
        spectrometer_dark_counts=rng.uniform(1, 5, (2, pixels)).astype(np.float32),
        band_wavelength_nm=[700.0, 800.0, 900.0],
        spectrometer_wavelength_nm=np.linspace(500, 1100, pixels),
        attrs={
            "camera": "vnir",
            "spectrometer": "vis-nir",
            "camera_saturation_count": 1023,
            "spectrometer_saturation_count": 65535,
        },
        sample_chunk=2,
    ) as writer:
        for b in range(2):
            writer.append(
                camera_counts=rng.integers(20, 1000, (2, rows, cols, bands)).astype(np.uint16),
                spectrometer_counts=rng.uniform(100, 60000, (2, pixels)).astype(np.float32),
                camera_integration_time_ms=0.5,
                spectrometer_integration_time_ms=0.5,
                time_ns=T0 + (2 * b + np.arange(2)) * 10**9,
            )
    return path


def _record(rng: np.random.Generator) -> CubeRecord:
    cube = rng.uniform(0, 1, (4, 5, 3)).astype(np.float32)
    return CubeRecord(
        cube,
        np.array([700.0, 800.0, 900.0]),
        np.array([10.0, 10.0, 10.0]),
        metadata={"frame": "a_0"},
        mask=(cube > 0.9).astype(np.uint8),
    )


def _seed_npz(d: Path, rng: np.random.Generator) -> Path:
    return save_cube_npz(d / "cube.npz", _record(rng), compress=bool(rng.integers(2)))


def _seed_envi(d: Path, rng: np.random.Generator) -> Path:
    return save_cube_envi(d / "cube.hdr", _record(rng))


def _seed_dataset(d: Path, rng: np.random.Generator) -> Path:
    root = d / "drive"
    for folder in ("SWIR_RAW", "SOLAR_SPECTRA", "METADATA"):
        (root / folder).mkdir(parents=True)
    for i in range(2):
        name = f"bag_{i}"
        np.save(root / "SWIR_RAW" / f"{name}.npy", rng.uniform(0, 8000, 4 * 5 * 9).astype(np.float32))
        np.save(root / "SOLAR_SPECTRA" / f"{name}.npy", rng.uniform(100, 60000, 384).astype(np.float32))
        meta = {
            "timestamp_ns": T0 + i * 10**9,
            "spectrometer_timestamp_ns": T0 + i * 10**9 + 5,
            "swir_integration_time_ms": 1.0,
            "nir_integration_time_ms": 50.0,
            "swir_shape": [4, 5, 9],
        }
        (root / "METADATA" / f"{name}.json").write_text(json.dumps(meta))
    return root


def _seed_bag(fmt: str) -> Callable[[Path, np.random.Generator], Path]:
    def seed(d: Path, rng: np.random.Generator) -> Path:
        flavour = BAG_FORMATS[fmt][0]
        path = d / ("drive.bag" if fmt == "ros1" else "drive")
        swir = load_camera("swir")
        with BagWriter(path, format=fmt) as w:
            for i in range(2):
                t = T0 + i * 10**8
                cube = rng.uniform(0, 8000, (4, 3, 9)).astype(np.float32)
                w.write(
                    "/imec/cube_data",
                    cube_message(cube, timestamp_ns=t, wavelength_nm=swir.wavelength_nm, flavour=flavour),
                    t,
                )
                s = rng.uniform(0, 60000, 128).astype(np.float32)
                w.write(
                    "/ibsen_nir/spectral_data",
                    spectrum_message(
                        s,
                        timestamp_ns=t + 3,
                        wavelength_nm=np.linspace(900, 1700, 128),
                        integration_time_ms=50.0,
                        flavour=flavour,
                    ),
                    t + 3,
                )
        return path

    return seed


# -- readers ---------------------------------------------------------------------------------------
def _read_raw(p: Path) -> None:
    frame = read_raw_frame(p)
    float(frame.saturation_value)


def _read_camera(p: Path) -> None:
    cam = load_camera(p)
    _ = cam.saturation_count, cam.cube_shape(), cam.responses
    if cam.sensor_rows * cam.sensor_cols <= 1 << 22:
        demosaic(np.zeros((cam.sensor_rows, cam.sensor_cols), np.uint16), cam, return_mask=True)


def _read_campaign(p: Path) -> None:
    c = open_campaign(p)
    for name in ("spectrometer_counts", "camera_integration_time_ms", "spectrometer_dark_counts"):
        c.load_small(name)
    for _ in c.sample_blocks(2):
        pass
    Preprocessing.from_campaign(c)


def _read_dataset(p: Path) -> None:
    for frame in open_dataset(p):
        with contextlib.suppress(FrameError, DatasetError):
            _ = frame.spectra
    for item in camera_items(open_dataset(p)):
        try:
            item.load_cube()
            item.load_spectrum()
        except (FrameError, DatasetError):
            pass


def _read_bag(p: Path) -> None:
    with BagReader(p) as bag:
        bag.spectra()
        for _ in bag.cubes():
            pass
        bag.count_cubes()


@dataclass(frozen=True)
class Reader:
    """A reader under test: how to build its seed, how to read, which errors it documents."""

    name: str
    seed: Callable[[Path, np.random.Generator], Path]
    read: Callable[[Path], None]
    documented: tuple[type[HyperdriveError], ...]
    #: the docstring's bound as bytes allocated per input byte (×3 ENVI, 1024× chunk inflation of bags, ...)
    bytes_factor: int = 8
    #: what a read returned, for inputs whose acceptance must leave the result unchanged (``silent`` otherwise)
    fingerprint: Callable[[Path, Any], str] | None = None

    def memory_bound(self, input_bytes: int) -> int:
        """Stated memory bound for an input of ``input_bytes`` [bytes] (tracemalloc peak)."""
        return min(MEMORY_BOUND, MEMORY_FLOOR + self.bytes_factor * input_bytes)


READERS: dict[str, Reader] = {
    r.name: r
    for r in (
        Reader("raw", _seed_raw, _read_raw, (RawFrameError,), 4),
        Reader("camera", _seed_camera, _read_camera, (SensorFileError, InputError), 64),  # XML tree ≈ 40× text
        Reader("campaign", _seed_campaign, _read_campaign, (CampaignError, InputError), 64),  # InputError: NaN darks
        Reader("npz", _seed_npz, load_cube_npz, (CubeFileError,), 1100),  # type: ignore[arg-type]  # deflate ≤ 1032:1
        Reader("dataset", _seed_dataset, _read_dataset, (DatasetError, FrameError), 8),
        Reader("ros1", _seed_bag("ros1"), _read_bag, (BagError,), 1100),
        Reader("mcap", _seed_bag("ros2-mcap"), _read_bag, (BagError,), 1100),
        Reader("sqlite", _seed_bag("ros2-sqlite3"), _read_bag, (BagError,), 1100),
        Reader("envi", _seed_envi, load_cube_envi, (CubeFileError,), 8),  # type: ignore[arg-type]
        Reader("model", fo.seed_model, fo.read_model, (ModelFileError,), 1100, fo.model_fingerprint),  # npz inflation
        Reader(
            "manifest",
            lambda d, rng: fo.seed_manifest(d, rng, _seed_dataset),
            fo.read_manifest,
            (HyperdriveError,),  # a resume may refuse with any documented error; it must never follow a bad record
            64,
            fo.manifest_fingerprint,
        ),
    )
}


# -- running ---------------------------------------------------------------------------------------
def _input_bytes(path: Path) -> int:
    """Bytes of the regular files that make up an input (the files beside a file input, or a folder's tree)."""
    files = path.rglob("*") if path.is_dir() else path.parent.glob("*")
    total = 0
    for p in files:
        try:
            if p.is_file():
                total += p.stat().st_size
        except OSError:
            pass
    return total


def run_one(reader: Reader, path: Path, mutation: str, timeout_s: float, *, memory: str = "rss") -> Outcome:
    """Run ``reader`` on ``path`` in a fresh worker with the time limit and memory caps."""
    pool = Pool(reader, memory=memory)
    try:
        return pool.run(path, mutation, timeout_s, _input_bytes(path))
    finally:
        pool.close()


def _warm() -> None:
    """Import and cache in the parent what every child needs, so forks start warm."""
    typestore("ros1")
    typestore("ros2")
    load_camera("vnir")
    load_camera("swir")


def fuzz(
    readers: list[str],
    inputs_per_reader: int,
    *,
    seed: int = 0,
    timeout_s: float = 10.0,
    workdir: Path | None = None,
    start: int = 0,
    memory: str = "rss",
    recycle: int = 500,
) -> list[Outcome]:
    """Run inputs ``start … start + inputs_per_reader - 1`` of each reader; deterministic for a given ``seed``.

    Input ``i`` of a reader is mutated with its own generator (``seed``, reader, ``i``), so chunks of
    a long run (``start``) give the same inputs as one run. Inputs are served by a reused worker
    process (:class:`fuzz_worker.Pool`: ``memory`` mode, a fresh worker every ``recycle`` inputs).
    """
    _warm()
    outcomes: list[Outcome] = []
    base = Path(tempfile.mkdtemp(prefix="hyperdrive-fuzz-", dir=workdir))
    try:
        for name in readers:
            reader = READERS[name]
            index = sorted(READERS).index(name)
            pristine = base / f"{name}-seed"
            pristine.mkdir()
            seed_path = reader.seed(pristine, np.random.default_rng([seed, index, 0]))
            warm = base / f"{name}-warm"
            shutil.copytree(pristine, warm, symlinks=True)
            pool = Pool(reader, memory=memory, warm=warm / seed_path.relative_to(pristine), recycle=recycle)
            try:
                for i in range(start, start + inputs_per_reader):
                    case = base / f"{name}-{i}"
                    shutil.copytree(pristine, case, symlinks=True)
                    target = case / seed_path.relative_to(pristine)
                    mutation = mutate(target, name, np.random.default_rng([seed, index, i + 1]))
                    outcomes.append(pool.run(target, f"#{i} {mutation}", timeout_s, _input_bytes(target)))
                    shutil.rmtree(case, ignore_errors=True)
            finally:
                pool.close()
    finally:
        shutil.rmtree(base, ignore_errors=True)
    return outcomes


@dataclass
class Summary:
    """Per-reader counts of outcome statuses and the failures."""

    counts: dict[str, Counter[str]] = field(default_factory=dict)
    failures: list[Outcome] = field(default_factory=list)
    peak_bytes: dict[str, int] = field(default_factory=dict)

    @classmethod
    def of(cls, outcomes: list[Outcome]) -> Summary:
        s = cls()
        for o in outcomes:
            s.counts.setdefault(o.reader, Counter())[o.status] += 1
            s.peak_bytes[o.reader] = max(s.peak_bytes.get(o.reader, 0), o.peak_bytes)
            if o.status not in {"accepted", "refused"}:  # undocumented, hang, memory, silent
                s.failures.append(o)
        return s

    def table(self) -> str:
        cols = ("accepted", "refused", "undocumented", "hang", "memory", "silent")
        lines = [f"{'reader':10s} {'inputs':>7s} " + " ".join(f"{c:>12s}" for c in cols) + f" {'peak MiB':>9s}"]
        for name, c in self.counts.items():
            row = " ".join(f"{c.get(k, 0):12d}" for k in cols)
            lines.append(f"{name:10s} {sum(c.values()):7d} {row} {self.peak_bytes[name] / 2**20:9.1f}")
        return "\n".join(lines)


def _read_jsonl(paths: list[Path]) -> list[Outcome]:
    """Outcomes appended by earlier (chunked) runs; the last outcome of a (reader, input) pair wins."""
    seen: dict[tuple[str, str], Outcome] = {}
    for path in paths:
        with path.open(encoding="utf-8") as fh:
            for line in fh:
                row = json.loads(line)
                o = Outcome(*(row[k] for k in ("reader", "mutation", "status", "detail", "peak_bytes", "seconds")))
                seen[(o.reader, o.mutation.split(" ", 1)[0] + f"@{row.get('seed')}")] = o
    return list(seen.values())


def _report(outcomes: list[Outcome], names: list[str], show: int) -> int:
    summary = Summary.of(outcomes)
    print(summary.table())
    for name in names:
        mine = [o for o in outcomes if o.reader == name]
        spent = sum(o.seconds for o in mine)
        if mine:
            print(f"{name}: {len(mine) / max(spent, 1e-9):.1f} inputs/s in the reader (worker)")
    for o in summary.failures[:show]:
        print(f"\n[{o.status}] {o.reader}: {o.mutation}\n  {o.detail}")
    print(f"\n{len(summary.failures)} failures")
    return 1 if summary.failures else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--inputs", type=int, default=1000, help="mutated inputs in total (split over the readers)")
    parser.add_argument("--per-reader", type=int, default=None, help="mutated inputs per reader (overrides --inputs)")
    parser.add_argument("--start", type=int, default=0, help="index of the first input (chunks of a long run)")
    parser.add_argument(
        "--chunk", type=int, default=0, help="run the readers in turn, this many inputs each, appending to --jsonl"
    )
    parser.add_argument("--reader", default="all", help=f"one of {sorted(READERS)} or 'all' (comma-separated ok)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=10.0, help="per-input time limit [s]")
    parser.add_argument("--memory", choices=MEMORY_MODES, default="rss", help="how the peak is measured")
    parser.add_argument("--jsonl", type=Path, default=None, help="append every outcome to this file")
    parser.add_argument("--summarize", type=Path, nargs="+", default=None, help="only report these --jsonl files")
    parser.add_argument("--show", type=int, default=10, help="failures to print in full")
    args = parser.parse_args(argv)
    names = sorted(READERS) if args.reader == "all" else args.reader.split(",")
    unknown = set(names) - set(READERS)
    if unknown:
        parser.error(f"unknown reader(s) {sorted(unknown)}; choose from {sorted(READERS)}")
    if args.summarize is not None:
        outcomes = _read_jsonl(args.summarize)
        print(f"{len(outcomes)} inputs from {', '.join(map(str, args.summarize))}")
        return _report(outcomes, sorted({o.reader for o in outcomes}), args.show)
    if args.chunk and args.jsonl is None:
        parser.error("--chunk needs --jsonl (each chunk's outcomes are appended as it finishes)")
    per = args.per_reader if args.per_reader is not None else max(1, args.inputs // len(names))
    step = args.chunk or per
    t0 = time.perf_counter()
    outcomes = []
    for first in range(args.start, args.start + per, step):
        n = min(step, args.start + per - first)
        for group in [[name] for name in names] if args.chunk else [names]:
            got = fuzz(group, n, seed=args.seed, timeout_s=args.timeout, start=first, memory=args.memory)
            outcomes += got
            if args.jsonl is not None:
                with args.jsonl.open("a", encoding="utf-8") as fh:
                    for o in got:
                        fh.write(json.dumps({**o.__dict__, "seed": args.seed, "memory": args.memory}) + "\n")
            if args.chunk:
                bad = sum(o.status not in {"accepted", "refused"} for o in got)
                print(f"{time.strftime('%H:%M:%S')} {group[0]} #{first}…#{first + n - 1}: {bad} failures", flush=True)
    wall = time.perf_counter() - t0
    print(
        f"{len(outcomes)} inputs (#{args.start}…#{args.start + per - 1} per reader), seed {args.seed}, {wall:.1f} s, "
        f"time limit {args.timeout} s, {args.memory} peak bound {MEMORY_FLOOR >> 20} MiB + k × input size "
        f"(at most {MEMORY_BOUND >> 20} MiB)"
    )
    return _report(outcomes, names, args.show)


if __name__ == "__main__":
    sys.exit(main())

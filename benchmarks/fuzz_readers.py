"""Fuzz every file reader of hyperdrive with mutated inputs built in code.

For each reader a small valid seed (a raw frame + sidecar, a camera XML, a campaign store, an
``.npz`` cube, a dataset folder, ROS 1 / MCAP / sqlite3 bags, an ENVI cube) is written to a
temporary folder, then mutated: bit flips, truncation, byte insertion, runs of 0x00/0xFF, edits of
numbers in text and in ``.npy``/zip headers (huge, negative, NaN, inf, not a number), JSON values
of the wrong type, and the file replaced by a FIFO, a symlink to ``/dev/zero``, a dangling or
looping symlink, or a folder. Each input runs in a forked child with a time limit, an address-space
cap and tracemalloc; an input passes when the reader returns or raises one of its documented
:class:`~hyperdrive.errors.HyperdriveError` subclasses, within the time limit and the memory
bound (``MEMORY_FLOOR`` + the reader's stated bytes per input byte, e.g. 1100× for formats whose
chunks may inflate; tracemalloc counts Python and NumPy allocations, the address-space cap the rest). ``tests/test_fuzz_readers.py`` runs a few hundred inputs in CI; the long run is

    python benchmarks/fuzz_readers.py --inputs 10000 --reader all [--seed 0] [--timeout 10]

and prints, per reader, the inputs run, accepted, refused (documented error), and failures by kind
(undocumented exception, hang, memory), with the first failures in full.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import resource
import select
import shutil
import signal
import struct
import sys
import tempfile
import time
import tracemalloc
import warnings
import zipfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hyperdrive.calibration.models.base import Preprocessing
from hyperdrive.errors import CampaignError, HyperdriveError, InputError, SensorFileError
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
#: hard address-space headroom of a child over the parent's, so a blow-up fails fast [bytes]
ADDRESS_HEADROOM = 3 << 30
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
    )
}


# -- mutations -------------------------------------------------------------------------------------
_HOSTILE_NUMBERS = [
    b"0",
    b"-1",
    b"1000000000",
    b"9223372036854775808",
    b"1e400",
    b"nan",
    b"inf",
    b"-inf",
    b"abc",
    b"4294967295",
    b"1e-45",
    b"3.5",
]
_HOSTILE_JSON: list[Any] = ["abc", 5, -1, 10**9, 10**19, 1e300, None, [], {}, True, [5], [1, 2], "nan"]
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _files(target: Path) -> list[Path]:
    if target.is_dir():
        return sorted(p for p in target.rglob("*") if p.is_file() and not p.is_symlink())
    siblings = [p for p in target.parent.iterdir() if p.is_file() and not p.name.startswith(".")]
    return sorted(siblings)


def _bytes_mutation(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    b = bytearray(data)
    kind = str(rng.choice(["flip", "truncate", "insert", "run", "number", "field"]))
    n = len(b)
    if kind == "flip" and n:
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(n))
            b[i] ^= 1 << int(rng.integers(8))
    elif kind == "truncate":
        b = b[: int(rng.integers(0, max(n, 1)))]
    elif kind == "insert":
        i = int(rng.integers(0, n + 1))
        b[i:i] = rng.integers(0, 256, int(rng.integers(1, 64))).astype(np.uint8).tobytes()
    elif kind == "run" and n:
        i = int(rng.integers(n))
        b[i : i + int(rng.integers(1, 16))] = bytes([int(rng.choice([0, 255]))]) * int(rng.integers(1, 16))
    elif kind == "number":
        # header numbers: .npy shapes, XML attributes, ENVI fields, YAML sizes
        head = int(min(n, rng.choice([256, 4096, n or 1])))
        matches = list(_NUMBER.finditer(bytes(b[:head])))
        if matches:
            m = matches[int(rng.integers(len(matches)))]
            b[m.start() : m.end()] = _HOSTILE_NUMBERS[int(rng.integers(len(_HOSTILE_NUMBERS)))]
    elif n >= 8:  # a binary length/size field: 4 or 8 bytes at an aligned offset made huge
        width = int(rng.choice([4, 8]))
        i = int(rng.integers(0, (n - width) // width + 1)) * width
        value = int(rng.choice([2**31 - 1, 2**32 - 1, 2**40, 2**63 - 1, 2**64 - 1]))
        b[i : i + width] = (value % (1 << (8 * width))).to_bytes(width, "little")
    return kind, bytes(b)


def _json_mutation(obj: Any, rng: np.random.Generator) -> Any:
    """Replace one value (at any depth) of a JSON document with a hostile one."""
    slots: list[tuple[Any, Any]] = []

    def walk(node: Any) -> None:
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else []
        for key, value in items:
            slots.append((node, key))
            walk(value)

    walk(obj)
    if slots:
        node, key = slots[int(rng.integers(len(slots)))]
        node[key] = _HOSTILE_JSON[int(rng.integers(len(_HOSTILE_JSON)))]
    return obj


def _npz_bomb(path: Path, rng: np.random.Generator) -> str:
    """An .npz whose cube entry declares gigabytes: zip directory and .npy header both edited."""
    shape = (int(rng.choice([40_000, 200_000])), 20_000, 3)
    header = {"descr": "<f4", "fortran_order": False, "shape": shape}
    text = repr(header).encode() + b" " * 16
    head = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text) + 1) + text + b"\n"
    with zipfile.ZipFile(path) as z:
        data = {n: z.read(n) for n in z.namelist() if n != "cube.npy"}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for n, v in data.items():
            z.writestr(n, v)
        z.writestr("cube.npy", head + bytes(1 << 16))
    raw = bytearray(path.read_bytes())
    declared = len(head) + 4 * int(np.prod(shape))
    # central-directory and local-header uncompressed sizes of cube.npy → the declared size (zip64 avoided)
    for sig, off in ((b"PK\x01\x02", 24), (b"PK\x03\x04", 22)):
        i = raw.find(sig)
        while i >= 0:
            name_at = i + (46 if sig == b"PK\x01\x02" else 30)
            nlen = struct.unpack_from("<H", raw, i + (28 if sig == b"PK\x01\x02" else 26))[0]
            if raw[name_at : name_at + nlen] == b"cube.npy":
                struct.pack_into("<I", raw, i + off, min(declared, 2**32 - 1))
            i = raw.find(sig, i + 4)
    path.write_bytes(bytes(raw))
    return f"zip bomb: cube.npy declares {declared} bytes"


def mutate(target: Path, reader: str, rng: np.random.Generator) -> str:
    """Mutate the seed at ``target`` in place; return a description of what was done."""
    files = _files(target)
    victim = files[int(rng.integers(len(files)))]
    rel = victim.relative_to(target if target.is_dir() else target.parent)
    roll = float(rng.random())
    if reader == "npz" and roll < 0.1:
        return _npz_bomb(victim if victim.suffix == ".npz" else target, rng)
    if roll < 0.12:
        kind = str(rng.choice(["fifo", "devzero", "dangling", "loop", "folder"]))
        victim.unlink()
        if kind == "fifo":
            os.mkfifo(victim)
        elif kind == "devzero":
            victim.symlink_to("/dev/zero")
        elif kind == "dangling":
            victim.symlink_to(victim.with_name("missing-target"))
        elif kind == "loop":
            victim.symlink_to(victim.name)
        else:
            victim.mkdir()
        return f"{rel}: replaced by a {kind}"
    if victim.name.endswith(".json") and roll < 0.55:
        try:
            doc = json.loads(victim.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError):
            doc = None
        if doc is not None:
            victim.write_text(json.dumps(_json_mutation(doc, rng)), encoding="utf-8")
            return f"{rel}: JSON value edited"
    kind, data = _bytes_mutation(victim.read_bytes(), rng)
    victim.write_bytes(data)
    return f"{rel}: {kind}"


# -- running ---------------------------------------------------------------------------------------
@dataclass
class Outcome:
    """What one input did: ``status`` is accepted, refused, undocumented, hang or memory."""

    reader: str
    mutation: str
    status: str
    detail: str = ""
    peak_bytes: int = 0
    seconds: float = 0.0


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


def _child(reader: Reader, path: Path, fd: int, bound: int) -> None:
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/statm") as fh:
        vm = int(fh.read().split()[0]) * resource.getpagesize()
    cap = vm + ADDRESS_HEADROOM
    if hard == resource.RLIM_INFINITY or cap < hard:
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    warnings.simplefilter("ignore")  # warnings are not findings; exceptions are
    tracemalloc.start()
    status, detail = "accepted", ""
    try:
        reader.read(path)
    except reader.documented as exc:
        status, detail = "refused", f"{type(exc).__name__}: {exc}"
    except MemoryError as exc:
        status, detail = "memory", f"MemoryError: {exc}"
    except BaseException as exc:  # every other exception is the finding
        status, detail = "undocumented", f"{type(exc).__module__}.{type(exc).__name__}: {exc}"[:2000]
    peak = tracemalloc.get_traced_memory()[1]
    if status != "memory" and peak > bound:
        status, detail = "memory", f"tracemalloc peak {peak} bytes > bound {bound} ({detail})"
    os.write(fd, json.dumps([status, detail[:2000], peak]).encode())
    os.close(fd)


def run_one(reader: Reader, path: Path, mutation: str, timeout_s: float) -> Outcome:
    """Run ``reader`` on ``path`` in a forked child with a time limit and memory caps."""
    bound = reader.memory_bound(_input_bytes(path))
    r, w = os.pipe()
    start = time.perf_counter()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        os.close(r)
        try:
            _child(reader, path, w, bound)
        finally:
            os._exit(0)
    os.close(w)
    chunks: list[bytes] = []
    deadline = start + timeout_s
    timed_out = False
    while True:
        left = deadline - time.perf_counter()
        if left <= 0:
            timed_out = True
            break
        ready, _, _ = select.select([r], [], [], left)
        if not ready:
            continue
        chunk = os.read(r, 1 << 16)
        if not chunk:
            break
        chunks.append(chunk)
    os.close(r)
    if timed_out:
        os.kill(pid, signal.SIGKILL)
    _, wait_status = os.waitpid(pid, 0)
    seconds = time.perf_counter() - start
    if timed_out:
        return Outcome(reader.name, mutation, "hang", f"no result after {timeout_s} s", seconds=seconds)
    if not chunks:
        return Outcome(reader.name, mutation, "memory", f"child died (wait status {wait_status})", seconds=seconds)
    status, detail, peak = json.loads(b"".join(chunks))
    return Outcome(reader.name, mutation, status, detail, peak, seconds)


def _warm() -> None:
    """Import and cache in the parent what every child needs, so forks start warm."""
    typestore("ros1")
    typestore("ros2")
    load_camera("vnir")
    load_camera("swir")


def fuzz(
    readers: list[str], inputs_per_reader: int, *, seed: int = 0, timeout_s: float = 10.0, workdir: Path | None = None
) -> list[Outcome]:
    """Run ``inputs_per_reader`` mutated inputs for each reader; deterministic for a given ``seed``."""
    _warm()
    outcomes: list[Outcome] = []
    base = Path(tempfile.mkdtemp(prefix="hyperdrive-fuzz-", dir=workdir))
    try:
        for index, name in enumerate(readers):
            reader = READERS[name]
            rng = np.random.default_rng([seed, index])
            pristine = base / f"{name}-seed"
            pristine.mkdir()
            seed_path = reader.seed(pristine, np.random.default_rng([seed, index, 0]))
            for i in range(inputs_per_reader):
                case = base / f"{name}-{i}"
                shutil.copytree(pristine, case, symlinks=True)
                target = case / seed_path.relative_to(pristine)
                mutation = mutate(target, name, rng)
                outcomes.append(run_one(reader, target, mutation, timeout_s))
                shutil.rmtree(case, ignore_errors=True)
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
            if o.status not in {"accepted", "refused"}:
                s.failures.append(o)
        return s

    def table(self) -> str:
        cols = ("accepted", "refused", "undocumented", "hang", "memory")
        lines = [f"{'reader':10s} {'inputs':>7s} " + " ".join(f"{c:>12s}" for c in cols) + f" {'peak MiB':>9s}"]
        for name, c in self.counts.items():
            row = " ".join(f"{c.get(k, 0):12d}" for k in cols)
            lines.append(f"{name:10s} {sum(c.values()):7d} {row} {self.peak_bytes[name] / 2**20:9.1f}")
        return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--inputs", type=int, default=1000, help="mutated inputs in total (split over the readers)")
    parser.add_argument("--reader", default="all", help=f"one of {sorted(READERS)} or 'all' (comma-separated ok)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=10.0, help="per-input time limit [s]")
    parser.add_argument("--show", type=int, default=10, help="failures to print in full")
    args = parser.parse_args(argv)
    names = sorted(READERS) if args.reader == "all" else args.reader.split(",")
    unknown = set(names) - set(READERS)
    if unknown:
        parser.error(f"unknown reader(s) {sorted(unknown)}; choose from {sorted(READERS)}")
    per = max(1, args.inputs // len(names))
    t0 = time.perf_counter()
    outcomes = fuzz(names, per, seed=args.seed, timeout_s=args.timeout)
    summary = Summary.of(outcomes)
    print(
        f"{len(outcomes)} inputs, seed {args.seed}, {time.perf_counter() - t0:.1f} s, "
        f"time limit {args.timeout} s, tracemalloc bound {MEMORY_FLOOR >> 20} MiB + k × input size "
        f"(at most {MEMORY_BOUND >> 20} MiB)"
    )
    print(summary.table())
    for o in summary.failures[: args.show]:
        print(f"\n[{o.status}] {o.reader}: {o.mutation}\n  {o.detail}")
    print(f"\n{len(summary.failures)} failures")
    return 1 if summary.failures else 0


if __name__ == "__main__":
    sys.exit(main())

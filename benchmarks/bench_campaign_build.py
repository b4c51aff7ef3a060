"""``campaign build`` throughput on full-size VNIR cubes from a ROS 1 bag, against a plain loop.

Run: ``python benchmarks/bench_campaign_build.py [--samples N] [--dir DIR]``. Writes a bag of N
synchronized samples (215×407×24 float32 ``DataCube`` + VIS-NIR ``Spectra``, 5 min apart) and a
bag of capped darks, then times, in the same process,

* the baseline: read every cube and spectrum with :class:`~hyperdrive.io.rosbag.BagReader` and
  write them to a store with :class:`~hyperdrive.io.campaign.CampaignWriter` (no pairing, no QC);
* :func:`~hyperdrive.io.campaign_build.build_campaign` (pairing, darks, QC, provenance, atomic swap).

Prints samples/s (wall) and samples per CPU-second of both, best of ``--repeat`` runs after a
warm-up, and their ratios. Target: ≥ 20 samples/s on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from hyperdrive.io.campaign import CampaignWriter
from hyperdrive.io.campaign_build import build_campaign
from hyperdrive.io.messages import cube_message, spectrum_message
from hyperdrive.io.rosbag import BagReader, BagWriter
from hyperdrive.sensors.camera import load_camera
from hyperdrive.sensors.spectrometer import load_spectrometer
from hyperdrive.simulation.materials import material_reflectance
from hyperdrive.simulation.sensors import CameraSimulator, SpectrometerSimulator, noon_reference_irradiance

T0_NS = 1_686_736_800_000_000_000
T_CAM_MS = 0.5


def write_bags(root: Path, n: int) -> tuple[Path, Path]:
    """A bag of ``n`` white samples and a bag of 3 capped darks."""
    rng = np.random.default_rng(0)
    cam = CameraSimulator(load_camera("vnir"), binning=1)
    spec_model = load_spectrometer("vis-nir")
    spec = SpectrometerSimulator(spec_model)
    e0 = noon_reference_irradiance()
    white = material_reflectance("spectralon")
    wl = cam.camera.wavelength_nm
    t_spec = spec_model.default_integration_time_ms
    main, darks = root / "day.bag", root / "darks.bag"
    with BagWriter(main, format="ros1") as w:
        for k in range(n):
            t = T0_NS + k * 300 * 10**9
            scale = 0.3 + 0.7 * np.sin(np.pi * (k + 0.5) / n)
            cube = cam.expose(cam.band_signal(e0 * scale, white, T_CAM_MS).astype(np.float32), T_CAM_MS, rng=rng)
            w.write("/ximea/cube", cube_message(cube, timestamp_ns=t, wavelength_nm=wl, flavour="ros1"), t)
            reading = spec.measure(e0 * scale, t_spec, rng=rng, reflectance=white)
            msg = spectrum_message(
                reading,
                timestamp_ns=t,
                wavelength_nm=spec_model.wavelength_nm,
                integration_time_ms=t_spec,
                flavour="ros1",
            )
            w.write("/ibsen_vnir/spectral_data", msg, t)
    with BagWriter(darks, format="ros1") as w:
        for k in range(3):
            t = T0_NS - 3600 * 10**9 + k * 10**9
            cube = cam.dark_frame(T_CAM_MS, rng=rng)
            w.write("/ximea/cube", cube_message(cube, timestamp_ns=t, wavelength_nm=wl, flavour="ros1"), t)
            msg = spectrum_message(
                spec.dark(t_spec, rng=rng),
                timestamp_ns=t,
                wavelength_nm=spec_model.wavelength_nm,
                integration_time_ms=t_spec,
                flavour="ros1",
            )
            w.write("/ibsen_vnir/spectral_data", msg, t)
    return main, darks


def baseline(main: Path, darks: Path, out: Path, block: int = 16) -> int:
    """Plain read-and-write loop: every cube with the spectrum of the same index, no checks."""
    cam, spec = load_camera("vnir"), load_spectrometer("vis-nir")
    with BagReader(darks) as bag:
        dark_cubes = np.stack([c.cube for c in bag.cubes()]).astype(np.uint16)
        dark_spectra = np.stack([s.counts for s in bag.spectra()])
    writer = CampaignWriter(
        out,
        camera_dark_counts=dark_cubes,
        spectrometer_dark_counts=dark_spectra,
        band_wavelength_nm=cam.wavelength_nm,
        spectrometer_wavelength_nm=spec.wavelength_nm,
        attrs={
            "camera": "vnir",
            "spectrometer": "vis-nir",
            "camera_saturation_count": 1023,
            "spectrometer_saturation_count": 65535,
        },
        sample_chunk=block,
        fast_compression=True,  # as built stores: the comparison is about the build, not the codec
    )
    n = 0
    with BagReader(main) as bag:
        spectra = bag.spectra()
        cubes, times = [], []
        for c in bag.cubes():
            cubes.append(np.clip(np.rint(c.cube), 0, 65535).astype(np.uint16))
            times.append(c.timestamp_ns)
            if len(cubes) == block:
                _flush(writer, cubes, times, spectra[n : n + block])
                n += len(cubes)
                cubes, times = [], []
        if cubes:
            _flush(writer, cubes, times, spectra[n : n + len(cubes)])
            n += len(cubes)
    writer.close()
    return n


def _flush(writer: CampaignWriter, cubes: list[np.ndarray], times: list[int], spectra: list) -> None:
    writer.append(
        camera_counts=np.stack(cubes),
        spectrometer_counts=np.stack([s.counts for s in spectra]),
        camera_integration_time_ms=np.full(len(cubes), T_CAM_MS),
        spectrometer_integration_time_ms=np.asarray([s.integration_time_ms for s in spectra]),
        time_ns=np.asarray(times, np.int64),
    )


def _timed(fn: object, repeat: int) -> tuple[float, float]:
    """Best wall and process-CPU seconds of ``repeat`` runs (CPU counts every thread)."""
    walls, cpus = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()  # type: ignore[operator]
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=48)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--dir", type=Path, default=None, help="work folder (default: a temporary one)")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_campaign_", dir=args.dir))
    try:
        t0 = time.perf_counter()
        main_bag, dark_bag = write_bags(root, args.samples)
        size_mb = main_bag.stat().st_size / 1e6
        print(f"wrote {args.samples} full-size VNIR samples ({size_mb:.0f} MB) in {time.perf_counter() - t0:.1f} s")
        n = args.samples
        runs = iter(range(1_000_000))

        def base() -> None:
            baseline(main_bag, dark_bag, root / f"base{next(runs)}.zarr")

        def build() -> None:
            rep = build_campaign(
                [main_bag],
                camera="vnir",
                out=root / f"built{next(runs)}.zarr",
                dark_sources=[dark_bag],
                camera_integration_time_ms=T_CAM_MS,
            )
            assert rep.n_samples == n, rep.summary()

        base()  # warm-up: imports, page cache
        build()
        wb, cb = _timed(base, args.repeat)
        wc, cc = _timed(build, args.repeat)
        print(f"baseline read+write loop: {n / wb:6.1f} samples/s wall, {n / cb:6.1f} samples per CPU-second")
        print(f"campaign build:           {n / wc:6.1f} samples/s wall, {n / cc:6.1f} samples per CPU-second")
        print(
            f"build / baseline: wall {wc / wb:.2f}, CPU {cc / cb:.2f}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
        )
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()

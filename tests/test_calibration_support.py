"""Small synthetic campaigns for the calibration tests (a known linear map + noise)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hyperdrive.io.campaign import CampaignWriter, open_campaign

D_I = 4095.0
D_S = 65535.0
T0_NS = 1_700_000_000 * 10**9  # 2023-11-14 22:13 UTC
DAY_NS = 86_400 * 10**9


def make_campaign(
    path: Path,
    *,
    rows: int = 12,
    cols: int = 16,
    bands: int = 6,
    n_pixels: int = 40,
    n_samples: int = 48,
    n_days: int = 3,
    noise: float = 2.0,
    seed: int = 0,
    nonlinear: float = 0.0,
    vary_times: bool = False,
    truth: bool = True,
    mix_noise: float = 0.1,
):
    """Write a campaign whose white cubes are ``gain · (A x) + dark`` in counts; return it opened."""
    rng = np.random.default_rng(seed)
    band_nm = np.linspace(520.0, 980.0, bands)
    spec_nm = np.linspace(500.0, 1000.0, n_pixels)
    yy, xx = np.mgrid[0:rows, 0:cols]
    rad2 = ((yy - rows / 2) / rows) ** 2 + ((xx - cols / 2) / cols) ** 2
    gain = (1.0 - 0.8 * rad2)[:, :, None] * rng.uniform(0.9, 1.1, (rows, cols, bands))
    dark_off = rng.uniform(20, 40, (rows, cols, bands))
    spec_dark = rng.uniform(300, 500, n_pixels)
    mix = np.eye(bands) + mix_noise * rng.normal(size=(bands, bands))
    cam_dark = np.stack([np.round(dark_off + rng.normal(0, 1, dark_off.shape)) for _ in range(5)])
    spec_darks = np.stack([np.round(spec_dark + rng.normal(0, 5, n_pixels)) for _ in range(5)])
    attrs = {
        "camera": "test-cam",
        "spectrometer": "test-spec",
        "camera_saturation_count": D_I,
        "spectrometer_saturation_count": D_S,
    }
    static = {"truth_pixel_gain": gain, "truth_dark_offset": dark_off} if truth else None
    w = CampaignWriter(
        path,
        camera_dark_counts=cam_dark.astype(np.uint16),
        spectrometer_dark_counts=spec_darks,
        band_wavelength_nm=band_nm,
        spectrometer_wavelength_nm=spec_nm,
        attrs=attrs,
        static_truth=static,
        sample_chunk=8,
    )
    per_day = -(-n_samples // n_days)
    for start in range(0, n_samples, 16):
        n = min(16, n_samples - start)
        idx = np.arange(start, start + n)
        level = rng.uniform(0.2, 0.9, (n, 1))
        tilt = rng.uniform(-0.3, 0.3, (n, 1))
        shape = 1.0 + tilt * (spec_nm[None, :] - 750.0) / 250.0
        spec_signal = level * shape * 0.6 * D_S  # dark-free counts at t_base
        t_spec = rng.choice([0.5, 1.0], size=n) if vary_times else np.full(n, 0.5)
        t_cam = rng.choice([0.5, 1.0], size=n) if vary_times else np.full(n, 0.5)
        spec = spec_signal * (t_spec[:, None] / 0.5) + spec_dark
        spec = np.round(spec + rng.normal(0, 20, spec.shape))
        mapped = spec_signal[:, np.argmin(np.abs(spec_nm[None, :] - band_nm[:, None]), axis=1)] / D_S
        band_signal = (mapped @ mix.T) * 0.5 * D_I
        band_signal += nonlinear * D_I * (mapped**2) @ mix.T
        band_signal *= t_cam[:, None] / 0.5
        scale = np.ones(n)
        white = gain[None] * band_signal[:, None, None, :] + dark_off[None] * scale[:, None, None, None]
        counts = np.clip(np.round(white + rng.normal(0, noise, white.shape)), 0, D_I)
        times = T0_NS + (idx // per_day) * DAY_NS + (idx % per_day) * 300 * 10**9
        w.append(
            camera_counts=counts.astype(np.uint16),
            spectrometer_counts=spec,
            camera_integration_time_ms=t_cam,
            spectrometer_integration_time_ms=t_spec,
            time_ns=times,
            truth={"truth_band_signal": band_signal, "truth_dark_scale": scale} if truth else None,
        )
    w.close()
    return open_campaign(path)


def test_make_campaign_round_trip(tmp_path: Path) -> None:
    c = make_campaign(tmp_path / "c.zarr", n_samples=20)
    assert c.n_samples == 20
    assert c.cube_shape == (12, 16, 6)
    assert c.has_truth

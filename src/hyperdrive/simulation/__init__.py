"""hyperdrive.simulation: physics-based simulated data with ground truth.

* :mod:`~hyperdrive.simulation.sun` — SPECTRL2 sunlight on a 1 nm grid (400–1800 nm), days, clouds.
* :mod:`~hyperdrive.simulation.materials` — reflectance library and MARMIT soil moisture.
* :mod:`~hyperdrive.simulation.sensors` — camera and spectrometer rendering (gain, vignetting, dark, noise).
* :mod:`~hyperdrive.simulation.campaign` — calibration campaigns (:func:`simulate_campaign`).
* :mod:`~hyperdrive.simulation.presets` — campaign sizes (``tiny``, ``demo``, ``paper``).

Submodules are imported on use, so ``import hyperdrive.simulation`` stays cheap.
"""

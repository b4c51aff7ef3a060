"""Batch calibration of recorded data: one run over a bag or dataset folder, resumable.

:mod:`.run` drives the run, :mod:`.sources` reads the recordings, :mod:`.outputs` writes the cubes and
:mod:`.manifest` keeps the resume state.
"""

from hyperdrive.pipeline.batch.manifest import RunSummary
from hyperdrive.pipeline.batch.run import calibrate_run

__all__ = ["RunSummary", "calibrate_run"]

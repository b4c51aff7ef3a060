"""Streaming calibration on the robot: :class:`~hyperdrive.pipeline.streaming.calibrator.Calibrator`.

:mod:`.records` holds the readings and results, :mod:`.white` the white reuse, :mod:`.maps` the terrain
maps of one frame, :mod:`.buffers` the cube pool and :mod:`.worker` the background thread.
"""

from hyperdrive.pipeline.streaming.calibrator import Calibrator

__all__ = ["Calibrator"]

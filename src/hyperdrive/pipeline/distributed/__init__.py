"""Calibration of a campaign store on a Dask cluster (:mod:`.run`); needs the ``dask`` extra."""

"""hyperdrive.calibration: white-reference generation and reflectance (paper Sections III–V).

Modules: :mod:`.wavelengths` (eqs. 6–7), :mod:`.normalize` (eqs. 8–10, 12), :mod:`.split`,
:mod:`.augment`, :mod:`.training` (streamed x/y view of a campaign), :mod:`.models` (mlr, mlp,
lowrank, file format, registry), :mod:`.metrics` and :mod:`.evaluate` (Table III),
:mod:`.reflectance` (eqs. 1, 19). Nothing heavy is imported here.
"""

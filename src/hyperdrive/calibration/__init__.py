"""hyperdrive.calibration: white-reference generation and reflectance (paper Sections III–V).

Modules: :mod:`.wavelengths` (eqs. 4–5), :mod:`.normalize` (eqs. 3, 6–7, 10), :mod:`.split`,
:mod:`.augment`, :mod:`.training` (streamed x/y view of a campaign), :mod:`.models` (mlr, mlp,
lowrank, file format, registry), :mod:`.metrics` and :mod:`.evaluate` (Table III),
:mod:`.reflectance` (eqs. 1, 11). Nothing heavy is imported here.
"""

"""Differentiable calibration of rocksph_jax runs against measured stress-strain curves.

Modules: `curves` (strain stations, resampling, curve files), `losses` (NRMSE + peak, peak
strain and modulus terms), `transforms` (case-unit parameters <-> unconstrained latents),
`problem` (the differentiable station curve: forward / reverse mode, or differences), `fit`
(Adam and Levenberg-Marquardt loops, multi-start, checkpoint / resume), `analysis`
(sensitivity, correlation, Laplace uncertainty, gradient norm along a run), `report` and
`interval_check` (the intervals and their check against the loss), `information` (the
Cramer-Rao bound of the parameters from the curve, realization spread included), `plots`, `cli`
(`rocksph calibrate`) and `options` (its options and their checks), the experiment scripts
`yang2022` and `cheng2018`, and `make_synthetic` (the SYNTHETIC curve in `data/`). See
docs/calibration.md.
"""

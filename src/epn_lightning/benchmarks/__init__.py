"""The measurements behind `epn-bench` (the entry point is `epn_lightning.bench`): `prepare_speed`,
`model` (train / infer), `fit`, `profile`, `whatif`, `startup`. Figures are printed and returned
as dicts. This package imports no torch; each measurement module imports what it needs."""

PRECISIONS: tuple[str, ...] = ("32", "bf16")
"""Benchmarked precisions: float32, and bfloat16 autocast (what `trainer.precision=bf16-mixed` runs)."""

"""The measurements behind `epn-bench` (the entry point is `epn_lightning.bench`): `prepare_speed`,
`model` (train / infer), `fit`, `profile`, `whatif`. Figures are printed and returned as dicts."""

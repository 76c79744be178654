"""Diagnostics of trained models beyond the standard metrics (python -m epn_lightning.analysis.<name>)."""

"""Data: raw readers, sample construction, cache and datamodules."""

"""epn-lightning: EPN trajectory prediction with PyTorch Lightning and Hydra."""

__version__ = "0.1.0"

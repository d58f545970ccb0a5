"""ogm_lightning: Occupancy Grid Map prediction with PyTorch Lightning."""

__version__ = "0.1.0"

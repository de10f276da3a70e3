"""ovrecon: offline open-vocabulary 3D reconstruction and BEV labeling of driving scenes."""

__version__ = "0.1.0"

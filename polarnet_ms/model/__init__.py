"""PolarNet model: PointNeXt encoder/decoder, fusion transformer, heads, text encoders."""
from .polarnet import PolarNet, PolarNetConfig, build_polarnet

__all__ = ["PolarNet", "PolarNetConfig", "build_polarnet"]

"""Simulation: renderer bootstrap, the shared RLBench-style scene, builders and success conditions.

Importing this package configures the renderer (lavapipe on CPU, the GPU when present) before
SAPIEN creates any render system.
"""

from .render import RendererError, configure_renderer

configure_renderer()

__all__ = ["RendererError", "configure_renderer"]

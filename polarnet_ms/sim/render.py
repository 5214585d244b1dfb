"""Renderer bootstrap: lavapipe (Mesa's CPU Vulkan) when there is no GPU, the GPU when there is one.

Importing ``polarnet_ms.sim`` calls :func:`configure_renderer` before SAPIEN builds a render system.
Override the choice with ``POLARNET_RENDER=cpu|gpu``.
"""

from __future__ import annotations

import glob
import os
import shutil

ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
INSTALL_HINT = ("run scripts/setup.sh, or install Debian's mesa-vulkan-drivers (>= 23.1) and libvulkan1")


class RendererError(RuntimeError):
    """No usable Vulkan device; the message says what to install."""


_backend: str | None = None


def _icd_files(pattern: str) -> list[str]:
    return sorted(f for d in ICD_DIRS for f in glob.glob(os.path.join(d, pattern)))


def _has_nvidia_gpu() -> bool:
    return bool(_icd_files("nvidia_icd*.json")) and (
        os.path.exists("/dev/nvidia0") or shutil.which("nvidia-smi") is not None)


def configure_renderer() -> str:
    """Choose and set up the render backend once per process; returns ``"cpu"`` or ``"gpu"``."""
    global _backend
    if _backend is not None:
        return _backend
    choice = os.environ.get("POLARNET_RENDER", "auto").lower()
    if choice not in ("auto", "cpu", "gpu"):
        raise RendererError(f"POLARNET_RENDER={choice!r}: use cpu, gpu or auto")
    if choice == "gpu" or (choice == "auto" and _has_nvidia_gpu()):
        _backend = "gpu"
        return _backend
    lavapipe = _icd_files("lvp_icd*.json")
    if not lavapipe:
        raise RendererError(f"no Vulkan driver found (lavapipe ICD missing in {', '.join(ICD_DIRS)}): {INSTALL_HINT}")
    os.environ["VK_ICD_FILENAMES"] = lavapipe[0]
    os.environ.setdefault("MS_RENDERER_LOG_LEVEL", "error")
    import sapien

    original = sapien.render.RenderSystem
    if not getattr(original, "_polarnet_cpu_patch", False):
        # SAPIEN 3.0.3 on lavapipe: a RenderSystem built with an explicit device finds no device.
        def render_system(*_args, **_kwargs):
            return original()

        render_system._polarnet_cpu_patch = True
        sapien.render.RenderSystem = render_system
    _backend = "cpu"
    return _backend


def render_backend_name() -> str:
    """The ``render_backend`` argument for ManiSkill envs matching the configured renderer."""
    return "gpu" if configure_renderer() == "gpu" else "cpu"


def check_renderer() -> None:
    """Build a render system once; raise :class:`RendererError` with a one-line hint if it fails."""
    configure_renderer()
    import sapien

    try:
        sapien.render.RenderSystem()
    except Exception as exc:  # SAPIEN raises RuntimeError with a Vulkan message
        raise RendererError(f"Vulkan rendering is unavailable ({str(exc).splitlines()[0]}): {INSTALL_HINT}") from exc

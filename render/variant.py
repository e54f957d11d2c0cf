"""Choosing Mitsuba's variant: ``cuda_ad_rgb`` on a GPU, else ``llvm_ad_rgb``, else ``scalar_rgb``.

``llvm_ad_rgb`` with Dr.Jit 1.5 needs libLLVM >= 19: older versions abort inside the ``direct`` and
``path`` integrators ("Cannot select ... fmaximum") or are refused, so they count as missing.
Dr.Jit loads the newest ``libLLVM*.so*`` in the system library folders, or ``DRJIT_LIBLLVM_PATH``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

from .errors import RenderError, RenderWarning

AUTO_ORDER = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
MIN_LLVM = (19, 0, 0)
LLVM_FIX = ("install libLLVM >= 19 (Debian/Ubuntu: apt-get install libllvm19, which ./dev.sh "
            "does when run as root) or point DRJIT_LIBLLVM_PATH at a libLLVM.so of version 19 "
            "or newer")


@dataclass(frozen=True)
class VariantChoice:
    name: str
    reason: str
    warning: str | None = None


def _compiled_variants() -> list[str]:
    import mitsuba as mi

    return list(mi.variants())


def _cuda_available() -> bool:
    """Whether Dr.Jit finds a CUDA device (False on machines without one or without a driver)."""
    try:
        import drjit as dr

        return bool(dr.has_backend(dr.JitBackend.CUDA))
    except Exception:  # pragma: no cover - depends on the machine
        return False


def _llvm_version() -> tuple[int, int, int] | None:
    """The version of the libLLVM that Dr.Jit loaded, or None when it found none."""
    try:
        import drjit as dr

        if not dr.has_backend(dr.JitBackend.LLVM):
            return None
        return tuple(int(x) for x in dr.detail.llvm_version())
    except Exception:  # pragma: no cover - depends on the machine
        return None


def choose_variant(requested: str | None = None) -> VariantChoice:
    """Pick the variant to render with; ``requested`` (e.g. from ``--variant``) overrides.

    Raises :class:`RenderError` when the requested variant is not compiled into this Mitsuba or
    its backend is missing here. Without a GPU and without LLVM >= 19 the choice is
    ``scalar_rgb`` with a warning that says why and how to fix it.
    """
    compiled = _compiled_variants()
    if requested:
        if requested not in compiled:
            raise RenderError(f"--variant {requested!r} is not available in this Mitsuba build; "
                              f"choose one of {', '.join(v for v in compiled if v.endswith('_rgb'))}")
        if requested.startswith("cuda_") and not _cuda_available():
            raise RenderError(f"--variant {requested!r} needs a CUDA GPU and none was found; use "
                              "llvm_ad_rgb or scalar_rgb, or leave --variant out")
        if requested.startswith("llvm_"):
            v = _llvm_version()
            if v is None or v < MIN_LLVM:
                found = "no libLLVM" if v is None else f"LLVM {'.'.join(map(str, v))}"
                raise RenderError(f"--variant {requested!r} needs libLLVM >= 19, found {found}; "
                                  f"{LLVM_FIX}, or use scalar_rgb")
        return VariantChoice(requested, "requested")
    if "cuda_ad_rgb" in compiled and _cuda_available():
        return VariantChoice("cuda_ad_rgb", "a CUDA GPU is available")
    v = _llvm_version()
    if "llvm_ad_rgb" in compiled and v is not None and v >= MIN_LLVM:
        return VariantChoice("llvm_ad_rgb", f"no CUDA GPU; LLVM {'.'.join(map(str, v))} found")
    found = "no libLLVM was found" if v is None else (
        f"only LLVM {'.'.join(map(str, v))} was found (Dr.Jit 1.5 needs >= 19)")
    msg = (f"rendering with scalar_rgb, about 100x slower than llvm_ad_rgb: no CUDA GPU and "
           f"{found}; to fix, {LLVM_FIX}")
    return VariantChoice("scalar_rgb", "fallback", warning=msg)


def set_variant(requested: str | None = None) -> VariantChoice:
    """:func:`choose_variant`, then activate it in Mitsuba (warning on the scalar fallback)."""
    import mitsuba as mi

    choice = choose_variant(requested)
    if choice.warning:
        warnings.warn(choice.warning, RenderWarning, stacklevel=2)
    mi.set_variant(choice.name)
    return choice

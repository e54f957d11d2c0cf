"""The rendering fixture of tests/render (the crash tests render tiny scenes)."""

from tests.render.conftest import llvm_variant  # noqa: F401

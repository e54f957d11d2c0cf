"""The one error type of ``render/``."""


class RenderError(RuntimeError):
    """Rendering cannot proceed; the message names the input that is wrong and what would work."""


class RenderWarning(UserWarning):
    """Rendering goes on, but slower or differently than asked (for example without LLVM)."""

"""The one error type of ``detect/``."""


class DetectError(ValueError):
    """Bad input to detection; the message says what was wrong and what is expected."""

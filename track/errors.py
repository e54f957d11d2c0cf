"""The one error type of ``track/``."""


class TrackError(ValueError):
    """Bad input to a tracker or solver; the message says what was wrong and what is expected."""

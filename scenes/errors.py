"""The one error type of ``scenes/``."""


class SceneError(ValueError):
    """A scene description is wrong; the message names the field and says what would be right."""

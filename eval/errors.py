"""The one error type of ``eval/``."""


class EvalError(ValueError):
    """Bad input to an evaluation stage; the message says what is wrong and what is expected."""

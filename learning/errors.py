"""Exception base of the ``learning`` package; each message says what was expected and what came."""


class LearningError(Exception):
    """Base of every error raised by ``learning``."""

"""Exception base of the ``models`` package."""


class ModelError(ValueError):
    """An MJCF builder got a value it cannot build (what was expected is in the message)."""

"""Exception base of the ``sim`` package; each message says what was expected and what came."""


class SimError(Exception):
    """Base of every error raised by ``sim``."""


class SpecError(SimError, ValueError):
    """A task or tool spec field is missing, of the wrong type or out of range."""


class RenderError(SimError, RuntimeError):
    """No headless OpenGL backend could be started, or a render failed."""


class DatasetError(SimError, OSError):
    """A dataset directory or file is missing, truncated, corrupt or of an unknown version."""

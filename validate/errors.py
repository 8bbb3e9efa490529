"""Exception base of the ``validate`` package; each message says what was expected and what came."""


class ValidateError(Exception):
    """Base of every error raised by ``validate``: a batch catches this and records the item."""


class MeshError(ValidateError, ValueError):
    """A tool mesh is empty, non-finite, degenerate or could not be repaired or decomposed."""


class ConfigError(ValidateError, ValueError):
    """A ``validate`` config field is out of range or names an unknown choice."""


class SceneError(ValidateError, RuntimeError):
    """The MuJoCo scene (task, JACO arm and hand, tool hulls) could not be built or compiled."""

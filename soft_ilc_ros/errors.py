"""One exception hierarchy for the whole package (the qbmove protocol roots its own under it)."""


class SoftIlcError(Exception):
    """Base class of every error raised on purpose by soft_ilc_ros."""


class ConfigError(SoftIlcError, ValueError):
    """A parameter or input file is missing, ill-typed or out of range.

    The message names the parameter, the allowed range and what was given.
    """


class InfeasibleTrajectoryError(ConfigError):
    """The actuator cannot realise the requested motion (e.g. (11) has no solution in range)."""


class StateError(SoftIlcError):
    """An operation was requested at a time when it cannot be carried out."""


class TaskMismatchError(StateError):
    """Stored learning belongs to a different task and must not be mixed with this one."""

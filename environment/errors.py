"""The one error base of the environment package; messages say what to do next.

Standard library only: robot processes import it (through the bus).
"""


class SwarmEnvironmentError(Exception):
    """Base class; raised for a world configuration or state that cannot be used."""


class ConfigError(SwarmEnvironmentError, ValueError):
    """A parameter outside its accepted range. The message names it, its range and the value."""


class BusError(SwarmEnvironmentError):
    """A Zenoh session or entity could not be set up or used; the message says what to do."""


class PkiError(SwarmEnvironmentError):
    """Certificates or keys of a secure run are missing, unreadable or do not match; the
    message names the file and how to make it."""


class RobotRefused(SwarmEnvironmentError):
    """A robot cannot run the run's policy (it said so, and left); the message says which."""


class JoinTimeout(SwarmEnvironmentError):
    """Not every robot joined within the join timeout; the message lists the missing ids.
    (Not TimeoutError: that is an OSError, which means a bad run description here.)"""


class StandingSwarmError(SwarmEnvironmentError):
    """A standing swarm (several runs through the same robot processes) cannot go on: a
    robot died or left between two runs. The runs already made are complete in their logs."""

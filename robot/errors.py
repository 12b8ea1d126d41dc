"""The one error base of the robot package; messages say what to do next."""


class RobotError(Exception):
    """Base class for robot-side errors."""


class PolicyConfigError(RobotError, ValueError):
    """A policy parameter outside its range. The message names it, its range and the value."""


class PolicyLoadError(RobotError, LookupError):
    """A policy that cannot be found or does not keep the contract; the message says why."""

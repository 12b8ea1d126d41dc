"""The one error base of the robot package."""


class RobotError(Exception):
    """Base class for robot-side errors."""


class PolicyConfigError(RobotError, ValueError):
    """A policy parameter outside its range. The message names it, its range and the value."""

"""The exception hierarchy: one root, specific subclasses that carry what a user needs to act.

The command line catches :class:`NasremError` and prints its message on one line (exit code 2 for
user mistakes, 1 for runtime faults); anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

from collections.abc import Callable


class NasremError(Exception):
    """Root of every error nasrem raises on purpose."""

    exit_code = 1


class ConfigError(NasremError):
    """A run configuration or robot description is invalid. ``key`` is the dotted path at fault."""

    exit_code = 2
    #: Other keys the error is about (a value that does not fit the robot: ``robot`` too), so that its
    #: source is ``--set`` when any of them was overridden there.
    also_keys: tuple[str, ...] = ()

    def __init__(self, key: str, message: str, source: str | None = None) -> None:
        self.key = key
        self.message = message
        self.source = source
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.source}: " if self.source else ""
        return f"{where}{self.key}: {self.message}" if self.key else f"{where}{self.message}"

    def with_source(self, source: str) -> ConfigError:
        """This error attributed to ``source`` (a file, or ``--set``), unless it names its own already
        (a robot description's error names that file). Same class and attributes otherwise."""
        if self.source is not None:
            return self
        err = type(self).__new__(type(self))
        err.__dict__.update(self.__dict__)
        err.source = source
        err.args = (err._text(),)
        return err


class ConfigErrors(ConfigError):
    """Several problems of one file or configuration, reported at once (each a :class:`ConfigError` with
    its own key and source). ``key`` is the first one's; the others are ``also_keys``."""

    def __init__(self, errors: list[ConfigError]) -> None:
        self.errors = list(errors)
        self.also_keys = tuple(e.key for e in self.errors[1:])
        first = self.errors[0]
        super().__init__(first.key, first.message, first.source)

    def _text(self) -> str:
        lines = [f"{len(self.errors)} problems:"] + [f"  {e}" for e in self.errors]
        return "\n".join(lines)

    def attributed(self, source_of: Callable[[ConfigError], str]) -> ConfigErrors:
        """Each problem attributed to its own source (``source_of(error)``: a file, or ``--set``)."""
        return ConfigErrors([e.with_source(source_of(e)) for e in self.errors])

    def with_source(self, source: str) -> ConfigError:
        return self.attributed(lambda e: source)


def raise_all(errors: list[ConfigError]) -> None:
    """Raise the one problem as it is, or several at once (:class:`ConfigErrors`); nothing for none."""
    if len(errors) == 1:
        raise errors[0]
    if errors:
        raise ConfigErrors(errors)


class RobotNotFound(ConfigError):
    """The robot name is neither a folder under ``robots/`` nor a path to a description file."""

    def __init__(self, name: str, available: list[str]) -> None:
        super().__init__("robot", f"unknown robot {name!r}; shipped robots are {', '.join(available)} (or give a path)")
        self.available = available


class UsageError(NasremError):
    """A command used where it cannot work (e.g. ``nasrem teleop`` without a terminal to read keys from)."""

    exit_code = 2


class KinematicsError(NasremError):
    """A kinematic quantity cannot be computed (e.g. an exact inverse at a singular configuration)."""


class SingularConfiguration(KinematicsError):
    """The Jacobian has lost rank where an exact inverse was requested."""


class GdsError(NasremError):
    """The global data system refused an operation (layout mismatch, wrong writer, missing segment)."""


class RuntimeFault(NasremError):
    """A process of the node set failed in a way the supervisor could not recover from."""

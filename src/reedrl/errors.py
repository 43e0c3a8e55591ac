"""User-facing errors. The CLI turns these into a one-line message and exit code 2."""

from __future__ import annotations

from collections.abc import Iterable


class ReedrlError(Exception):
    """Base class for errors caused by user input (names, configs, run directories)."""


class ConfigError(ReedrlError, ValueError):
    """An impossible or invalid configuration value; the message names the field."""


class UnknownNameError(ReedrlError, KeyError):
    """A name (task, algorithm, teacher, sampler, ...) that is not registered."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind, self.name, self.valid = kind, name, sorted(valid)
        super().__init__(f"unknown {kind} {name!r}; valid choices: {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would repr() the message otherwise
        return str(self.args[0])


class RunDirectoryError(ReedrlError):
    """A run directory that cannot be resumed (missing, corrupt or foreign)."""


class ReportError(ReedrlError):
    """Runs that cannot be reported as asked (``reedrl report --strict``: a missing reference)."""


def lookup(registry: dict, kind: str, name: str):
    """Return ``registry[name]`` or raise :class:`UnknownNameError` listing the valid names."""
    try:
        return registry[name]
    except KeyError:
        raise UnknownNameError(kind, name, registry) from None


class RunWarning(UserWarning):
    """Something a run's user must know (labels that teach nothing, labels given up on
    resume); the CLI prints it as one ``reedrl: warning:`` line."""


class BudgetWarning(RunWarning):
    """A preset's feedback budget that its schedule cannot spend (the paper's Tables 3 and 4
    disagree for MetaWorld): the run is configured with the budget it can spend. The CLI prints
    it as one ``reedrl: warning:`` line."""


class ProfileNote(RunWarning):
    """A value a profile chose for the user's flags (``--profile demo --feedback N`` picks M);
    the CLI prints it as one ``reedrl: note:`` line."""

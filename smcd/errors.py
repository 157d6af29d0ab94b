"""The package's exception tree, split by phase (STYLE.md, Errors).

`smcd.control` and `smcd.protocol` are pure and import nothing of the project, so the
protocol's codec errors live in `smcd.protocol.errors`; they are re-exported here so that
callers catch everything from one place.
"""

from __future__ import annotations


class SmcdError(Exception):
    """Root of every error smcd raises on purpose."""


class ConfigError(SmcdError, ValueError):
    """A configuration value is missing, of the wrong type or out of range.

    `path` is the key's full dotted path (``controller.joints[0].alpha1``).
    """

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"{path}: {reason}" if path else reason)
        self.path = path
        self.reason = reason


class InitError(SmcdError):
    """Start-up failed: bus unavailable, drives did not answer, socket in use."""


class OutputError(SmcdError):
    """A file smcd creates (a recording, the control socket) cannot be created or written:
    exit 1, a runtime failure, not 3, which is for the bus and the drives."""


class OperationError(SmcdError):
    """A failure while running (bus send failures, a dead receive thread)."""


class SmcdTimeout(SmcdError, TimeoutError):
    """Something did not happen within its deadline."""


class MissingExtra(SmcdError):
    """An optional capability's packages are not installed (a usage error: exit 2)."""


def require(module: str, extra: str, what: str):
    """Import `module` of the optional extra `extra`, or say in one line how to get it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingExtra(f"{what} needs the '{extra}' extra: "
                           f"pip install 'smcd[{extra}]'") from err

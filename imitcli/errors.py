"""Errors a user can cause. The CLI prints them as one line and exits non-zero; tracebacks are for bugs."""


class UserError(Exception):
    """A mistake the user can fix: a bad config value, a missing file, a busy port.

    The message is one line that names the thing and says how to fix it.
    """

    exit_code = 2


class ConfigError(UserError):
    """A config value, key or group option is invalid."""


class SceneError(UserError):
    """A scene file is malformed."""


class RunBusy(UserError):
    """Another live process holds the run directory's lock (it is writing that run)."""


class RunMismatch(UserError):
    """The run directory holds a run whose identity (its result-changing config) differs from the command's."""


class RunDamaged(UserError):
    """A bookkeeping file of a run directory (status.json, metrics.csv, identity.json) cannot be read."""


class DiskError(UserError):
    """A write failed because the disk is full, the file system is read-only or access is denied."""
